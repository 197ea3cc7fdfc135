"""Checkpoint and resume after a real signal and after SIGKILL at any instant, the run folder's lock,
determinism, non-finite guards, memory chunks."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import orbax.checkpoint as ocp

from conftest import TINY_DDQN, TINY_DDQN_LONG, TINY_PPO, sets, train_agents

from psrl_jax import checkpoint, cli, memory, outputs, programs, run_folder, runner, train
from psrl_jax.agents import agent_grid
from psrl_jax.config import make_config
from psrl_jax.errors import MemoryTooSmall
from psrl_jax.observers import Observer
from psrl_jax.run_folder import RunFolder
from psrl_jax.trainers import make_trainer

TINY = {**TINY_DDQN, "total_steps": 96}
ROOT = Path(__file__).resolve().parent.parent


def _final_metrics(out: Path, evals: int, group: int = 0):
    with np.load(out / "checkpoint" / f"group-{group:03d}" / f"evals-{evals:04d}.npz") as data:
        return {k: data[k] for k in data.files}


def test_a_run_killed_half_way_and_resumed_ends_with_the_uninterrupted_metrics(tmp_path, capsys):
    args = ["--env", "cartpole", "--seeds", "2", "--no-progress", *sets(TINY_DDQN_LONG)]
    interrupted = tmp_path / "interrupted"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    child = subprocess.Popen([sys.executable, "-m", "psrl_jax.train", *args, "--out", str(interrupted)],
                             cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    progress = interrupted / "checkpoint" / "group-000" / "progress.json"
    deadline = time.time() + 240
    while not progress.exists() and child.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    spec = {name: (interrupted / name).read_bytes() for name in ("run.json", "config.yaml")}
    assert train.main(["--resume", str(interrupted), "--no-progress"]) == 2  # the run is alive: both refused
    assert train.main([*args, "--out", str(interrupted)]) == 2
    in_use = f"error: {interrupted} is in use by process {child.pid} on {socket.gethostname()} ("
    assert [line[:len(in_use)] for line in capsys.readouterr().err.splitlines()] == [in_use, in_use]
    assert spec == {name: (interrupted / name).read_bytes() for name in spec}  # and wrote nothing
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 130, err  # stopped by the signal, not finished
    done = json.loads(progress.read_text())["evals_done"]
    assert 1 <= done < 8 and f"--resume {interrupted}" in err
    assert "SIGTERM: stopping after the evaluation segment that is running, with a checkpoint\n" in err
    so_far = (interrupted / "metrics.csv").read_text().splitlines()  # as the last checkpoint left it
    assert (interrupted / "curves.png").stat().st_size > 10_000  # and its figure

    assert train.main(["--resume", str(interrupted), "--no-progress"]) == 0
    uninterrupted = tmp_path / "uninterrupted"
    assert train.main([*args, "--out", str(uninterrupted)]) == 0
    resumed, reference = _final_metrics(interrupted, 8), _final_metrics(uninterrupted, 8)
    assert set(resumed) == set(reference)
    for name in reference:  # bit for bit
        np.testing.assert_array_equal(resumed[name], reference[name], err_msg=name)
    assert (interrupted / "metrics.csv").read_text() == (uninterrupted / "metrics.csv").read_text()
    header, *rows = (uninterrupted / "metrics.csv").read_text().splitlines()  # agent, seed, k, beta, eval, ...
    assert so_far == [header, *(r for r in rows if int(r.split(",")[4]) < done)]  # each agent's first evaluations
    config, agents, chunk = RunFolder(interrupted).load_spec()
    assert runner.run_agents(config, agents, interrupted, chunk=chunk).compile_s == 0  # finished: nothing compiled
    summary = json.loads((interrupted / "summary.json").read_text())
    assert train.main(["--resume", str(interrupted), "--no-progress"]) == 0
    assert json.loads((interrupted / "summary.json").read_text()) == summary  # the timing of the run is kept
    steps = resumed["env_steps"].astype(np.int64)  # [agents, evals]: the speed counts only what the resume ran
    np.testing.assert_allclose(summary["env_steps_per_s"] * summary["run_s"], (steps[:, -1] - steps[:, done - 1]).sum())


# The kill series: one tiny run of two groups (3 agents in groups of 2, the second padded), each group
# checkpointed at 2 of its 4 evaluations. Run once whole, it counts the instants it meets: each
# evaluation segment's results fetched (compute), each orbax write under way (write), each rename into
# the run folder (an atomic write's last step, orbax's too) and each removal from it (old checkpoints,
# the lock). Then a child process runs it and kills itself with SIGKILL at one of them; continued as a
# user would continue it, the run must end with the files of the run that was not killed.
KILLED = {**TINY_DDQN, "num_evals": 4, "checkpoint_every": 2}
KILL_ARGS = ["--env", "cartpole", "--method", "true-state", "--seeds", "3", "--chunk", "2", "--no-progress",
             *sets(KILLED)]  # true-state: the cheapest programs to trace, with every file a pixel run has
KILLS, KILLS_IN_CI = 20, 3  # --all-kills (conftest.py) runs all 20
TESTS = Path(__file__).resolve().parent


def _instants(out: Path, at: str, met: list[str]) -> list:
    """Note each instant of a run into `out` in `met` (its kind), and SIGKILL this process at the one
    named `at` ("KIND#N": the N-th of that kind). -> the (owner, name, original) to put back."""
    out = os.path.realpath(out)

    def instant(kind):
        met.append(kind)
        if f"{kind}#{met.count(kind)}" == at:
            os.kill(os.getpid(), signal.SIGKILL)

    def name(path):  # a path in the run folder, as its kind names it (orbax's temporary names without their time)
        path = os.path.realpath(path)
        return re.sub(r"tmp-[0-9]+", "tmp", path[len(out) + 1:]) if path.startswith(out + os.sep) else None

    def hook(owner, attr, kind, path_arg=None):
        real = getattr(owner, attr)

        def hooked(*a, **k):
            if path_arg is None or name(a[path_arg]):
                instant(kind if path_arg is None else f"{kind} {name(a[path_arg])}")
            return real(*a, **k)

        setattr(owner, attr, hooked)
        return owner, attr, real

    return [hook(programs, "fetch", "compute"), hook(ocp.StandardCheckpointer, "wait_until_finished", "write"),
            *(hook(owner, attr, "rename", 1) for owner, attr in ((os, "replace"), (os, "rename"))),
            *(hook(owner, attr, "remove", 0) for owner, attr in ((shutil, "rmtree"), (Path, "unlink")))]


def killed_child(argv: list[str]) -> None:
    """The child process of a kill: train KILL_ARGS into argv[0], killed at the instant argv[1]."""
    _instants(Path(argv[0]), argv[1], [])
    sys.exit(train.main([*KILL_ARGS, "--out", argv[0]]))


def _kill_child(out: Path, at: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    script = f"import sys; sys.path.insert(0, {str(TESTS)!r}); import test_reliability as t; t.killed_child(sys.argv[1:])"
    return subprocess.run([sys.executable, "-c", script, str(out), at], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)


def spread(met: list[str], n: int) -> list[str]:
    """n instants of a run's `met` ones, as KIND#N, spread over its four kinds and, within each kind,
    over the run (the middle of n equal parts of its instants), in the order they come."""
    labelled = [f"{kind}#{met[: i + 1].count(kind)}" for i, kind in enumerate(met)]
    kinds = ("compute", "write", "rename", "remove")
    chosen = []
    for j, kind in enumerate(kinds):
        of_kind = [label for label in labelled if label.split(" ")[0].split("#")[0] == kind]
        count = n // len(kinds) + (j < n % len(kinds))
        chosen += [of_kind[int((c + 0.5) * len(of_kind) / count)] for c in range(count)]
    return sorted(chosen, key=labelled.index)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """-> (the run folder of the run not killed, the instants it met)."""
    out, met = tmp_path_factory.mktemp("kills") / "uninterrupted", []
    hooked = _instants(out, "", met)
    try:
        assert train.main([*KILL_ARGS, "--out", str(out)]) == 0
    finally:
        for owner, attr, real in hooked:
            setattr(owner, attr, real)
    return out, met


def pytest_generate_tests(metafunc):
    """The kills of the series: KILLS_IN_CI of them, or with --all-kills all KILLS."""
    if "kill" in metafunc.fixturenames:
        metafunc.parametrize("kill", range(KILLS if metafunc.config.getoption("--all-kills") else KILLS_IN_CI))


def _files(folder: Path) -> list[str]:
    """A run folder's files and folders, but for the insides of its orbax checkpoints (named at random)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if len(p.relative_to(folder).parts) <= 3)


def test_a_run_killed_at_any_instant_and_resumed_ends_with_the_uninterrupted_metrics(uninterrupted, kill, tmp_path,
                                                                                      capsys, pytestconfig):
    """Kill `kill` of the series (spread), then --resume: metrics.csv row for row, the checkpoints' metrics
    bit for bit and the folder's files as the run not killed left them."""
    reference, met = uninterrupted
    assert len(met) >= 2 * KILLS and len(set(spread(met, KILLS))) == KILLS  # enough instants to spread over
    at = spread(met, KILLS if pytestconfig.getoption("--all-kills") else KILLS_IN_CI)[kill]
    out = tmp_path / "killed"
    child = _kill_child(out, at)
    assert child.returncode == -signal.SIGKILL, f"{at}: {child.stderr[-3000:]}"
    stale = (out / "lock.json").exists()
    if (out / "run.json").is_file():
        assert train.main(["--resume", str(out), "--no-progress"]) == 0, at
    else:  # killed before the run was written: there is nothing to resume, and the command starts it again
        assert train.main(["--resume", str(out), "--no-progress"]) == 2
        assert train.main([*KILL_ARGS, "--out", str(out)]) == 0, at
    err = capsys.readouterr().err
    assert ("which is gone (killed?): its lock is taken over" in err) == stale, err
    assert (out / "metrics.csv").read_text() == (reference / "metrics.csv").read_text(), at  # row for row
    for g in (0, 1):
        resumed, whole = (_final_metrics(folder, 4, g) for folder in (out, reference))
        for name in whole:
            np.testing.assert_array_equal(resumed[name], whole[name], err_msg=f"{at}: {name}")
    assert _files(out) == _files(reference), at  # nothing left over of the killed writes


def test_a_stale_lock_is_taken_over_and_one_of_another_host_refused(uninterrupted, tmp_path, capsys):
    """A lock file whose process is gone (here one that has exited) is taken over with a warning; one
    naming another host, whose processes cannot be seen from here, is refused in one line."""
    out = tmp_path / "run"
    shutil.copytree(uninterrupted[0], out)
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    holder = {"pid": int(gone.stdout), "host": socket.gethostname(), "since": "2026-12-24 09:00:00",
              "command": "/usr/bin/psrl-train --env cartpole"}
    (out / "lock.json").write_text(json.dumps(holder))
    assert train.main(["--resume", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert (f"warning: {out / 'lock.json'} names process {holder['pid']} on {holder['host']} (psrl-train, since "
            "2026-12-24 09:00:00), which is gone (killed?): its lock is taken over\n") in err
    assert not (out / "lock.json").exists()  # and given back at the end
    (out / "lock.json").write_text(json.dumps({**holder, "host": "elsewhere"}))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert train.main(["--resume", str(out), "--no-progress"]) == 2
    assert re.fullmatch(rf"error: {re.escape(str(out))} is in use by process {holder['pid']} on elsewhere "
                        rf"\(psrl-train, since 2026-12-24 09:00:00\); wait for it to end, then try again; if that "
                        rf"process has ended, delete {re.escape(str(out / 'lock.json'))}\n", capsys.readouterr().err)
    assert before == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}


def test_a_ctrl_c_that_aborts_ends_in_one_line_that_says_what_is_kept(tmp_path, monkeypatch, capsys):
    """A KeyboardInterrupt (a Ctrl-C while compiling, or a second while training) out of the run: exit
    130 and one line, which names --resume where a checkpoint was written, and no traceback."""
    def aborted(*_, **__):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_agents", aborted)
    config = make_config("cartpole", overrides=TINY)
    assert cli.run_for_shell(config, [], RunFolder(tmp_path), False, None, "psrl_jax.train") == (None, 130)
    assert capsys.readouterr().err == "\naborted by Ctrl-C before the run's first checkpoint\n"
    (tmp_path / "checkpoint" / "group-000").mkdir(parents=True)
    (tmp_path / "checkpoint" / "group-000" / "progress.json").write_text("{}")
    assert cli.run_for_shell(config, [], RunFolder(tmp_path), False, None, "psrl_jax.sweep") == (None, 130)
    assert capsys.readouterr().err == (f"\naborted by Ctrl-C; the last checkpoint is kept: python -m psrl_jax.sweep "
                                       f"--resume {tmp_path} continues from it\n")


def test_same_config_and_seed_give_bit_identical_metrics():
    config = make_config("pendulum", overrides=TINY_PPO)
    a, b = train_agents(config, seeds=2).metrics, train_agents(config, seeds=2).metrics
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_deterministic_reaches_every_compile_of_a_run(monkeypatch):
    """What the key does to a GPU's kernels is measured on one (docs/performance.md); here, that each
    program of a run is compiled with XLA's option, and none without the key."""
    seen = []
    compile_ = jax.stages.Lowered.compile
    monkeypatch.setattr(jax.stages.Lowered, "compile", lambda self, options=None: seen.append(options) or
                        compile_(self, options))
    config = make_config("pendulum", overrides=TINY_PPO)
    trainer = make_trainer(config)
    programs.compile_programs(config.replace(deterministic=True), trainer, 1)
    assert seen == [{"xla_gpu_deterministic_ops": True}] * 4  # fresh, prefill, run, the finiteness check
    seen.clear()
    programs.compile_programs(config, trainer, 1)
    assert seen == [None] * 4


def test_a_checkpoint_that_cannot_be_written_raises_write_failed_and_leaves_nothing(tmp_path):
    """A file size limit (as a full disk would) makes orbax's write fail: WriteFailed with the OS's reason."""
    script = ("import sys, jax; from psrl_jax import checkpoint\n"
              "try: checkpoint.save(sys.argv[1], {'x': jax.random.uniform(jax.random.key(0), (1 << 20,))})\n"
              "except checkpoint.WriteFailed as e: print(e)")  # 4 MiB of random floats: no compression helps
    # files of at most 1 MiB; SIGXFSZ ignored, so an oversized write fails with EFBIG instead of killing python
    limited = ["bash", "-c", 'ulimit -f 1024; trap "" XFSZ; exec "$@"', "limited", sys.executable]
    child = subprocess.run([*limited, "-c", script, str(tmp_path / "ck")], cwd=ROOT, capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert child.stdout.startswith(f"could not write the checkpoint {tmp_path / 'ck'}: "), child.stdout + child.stderr
    assert "File too large" in child.stdout
    assert not list(tmp_path.iterdir())  # the partial checkpoint was removed


def test_a_failed_checkpoint_stops_the_run_with_one_line(tmp_path, capsys, monkeypatch):
    def full_disk(group, *_):
        raise checkpoint.WriteFailed(f"could not write the checkpoint {group.path}/evals-0001: No space left on device")

    monkeypatch.setattr(run_folder.GroupCheckpoint, "save", full_disk)
    code = train.main(["--env", "cartpole", "--no-progress", "--out", str(tmp_path / "r"), *sets(TINY)])
    err = capsys.readouterr().err
    assert code == 3 and "error: could not write the checkpoint" in err and "No space left on device" in err
    assert "no checkpoint of this group was written; free up to" in err and "or write elsewhere with --out" in err


def test_metrics_that_cannot_be_written_stop_the_run_keeping_the_checkpoint(tmp_path, capsys, monkeypatch):
    def full_disk(*_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs, "write_metrics", full_disk)
    out = tmp_path / "r"
    code = train.main(["--env", "cartpole", "--no-progress", "--out", str(out), *sets(TINY)])
    err = capsys.readouterr().err
    assert code == 3 and err == (f"\nerror: could not write the metrics so far ([Errno 28] No space left on device); "
                                 f"the checkpoint is in {out / 'checkpoint' / 'group-000'}, and --resume {out} "
                                 "continues from it\n")
    assert (out / "checkpoint" / "group-000" / "progress.json").is_file()


def test_chunks_equal_the_chunks_run_by_hand(tmp_path):
    config = make_config("cartpole", overrides=TINY)
    agents = agent_grid(config, {"k": [0, 1], "beta": [1.0]}, seeds=1)
    frames = (1, config.buffer_size // config.num_envs, config.num_envs, 16, 16)  # a group's replay frames

    class Recorder(Observer):  # told of each group, of each evaluation's metrics and of each checkpoint
        calls, saved, buffers_alive = [], [], []

        def on_group_start(self, group, agents, evals_done):
            self.calls.append(("start", group, evals_done))
            self.buffers_alive.append(sum(x.shape == frames and x.dtype == np.uint8 for x in jax.live_arrays()))

        def on_eval(self, group, evals_done, metrics):
            self.calls.append(("eval", group, evals_done, metrics["return"].shape, *metrics["return"][:, -1].tolist()))

        def on_checkpoint(self, group, evals_done, metrics):  # one per group here, at its end
            self.saved.append([g["return"].tolist() for g in metrics])

    chunked = runner.run_agents(config, agents, tmp_path, Recorder(), chunk=1)
    assert chunked.groups == 2
    returns = chunked.metrics["return"]  # [agents, evals]
    assert Recorder.saved == [[returns[:1].tolist()], [returns[:1].tolist(), returns[1:].tolist()]]
    assert Recorder.calls == [("start", 0, 0), ("eval", 0, 1, (1, 1), returns[0, 0]), ("eval", 0, 2, (1, 1), returns[0, 1]),
                              ("start", 1, 0), ("eval", 1, 1, (1, 1), returns[1, 0]), ("eval", 1, 2, (1, 1), returns[1, 1])]
    assert Recorder.buffers_alive == [1, 1]  # the first group's buffers are freed before the second's are made
    for i, agent in enumerate(agents):
        alone = runner.run_agents(config, [agent], chunk=1).metrics
        for name, value in alone.items():
            np.testing.assert_array_equal(chunked.metrics[name][i], value[0], err_msg=name)


def test_the_curves_of_an_unfinished_run_draw_the_groups_with_the_most_evaluations(tmp_path, monkeypatch):
    """Groups of 2 agents: the first done (4 evaluations), the second (1 agent) with 2 so far."""
    agents = [{"seed": 0, "k": 0}, {"seed": 1, "k": 0}, {"seed": 0, "k": 2}]
    steps = np.array([[10, 20, 30, 40]] * 2)
    first = {"env_steps": steps, "return": np.array([[1., 2, 3, 4], [5, 6, 7, 8]]), "state_mse": np.ones((2, 4))}
    second = {"env_steps": steps[:1, :2], "return": np.array([[9., 10]]), "state_mse": np.ones((1, 2))}
    drawn = {}
    monkeypatch.setattr(outputs.plots, "learning_curves",
                        lambda curves, path, title: drawn.update(curves) or Path(path).write_bytes(b"png"))
    config = make_config("cartpole", overrides={"num_evals": 4})
    outputs.write_curves(RunFolder(tmp_path), config, agents, [first, second])
    assert list(drawn) == ["K=0"] and (tmp_path / "curves.png").read_bytes() == b"png"  # the second joins when done
    np.testing.assert_array_equal(drawn["K=0"]["env_steps"], [10, 20, 30, 40])
    np.testing.assert_array_equal(drawn["K=0"]["return"], [[1, 2, 3, 4], [5, 6, 7, 8]])
    drawn.clear()
    outputs.write_curves(RunFolder(tmp_path), config, agents, [{k: v[:, :3] for k, v in first.items()}])  # the second not begun
    assert list(drawn) == ["K=0"]
    np.testing.assert_array_equal(drawn["K=0"]["return"], [[1, 2, 3], [5, 6, 7]])
    drawn.clear()
    second = {"env_steps": steps[:1], "return": np.array([[9., 10, 11, 12]]), "state_mse": np.ones((1, 4))}
    outputs.write_curves(RunFolder(tmp_path), config, agents, [first, second])  # both done
    assert list(drawn) == ["K=0", "K=2"]
    np.testing.assert_array_equal(drawn["K=2"]["return"], [[9, 10, 11, 12]])


def test_a_non_finite_loss_stops_the_run_naming_the_agent(tmp_path, capsys):
    values = {**TINY, "reward_scale": 1e38, "lr": 1.0}
    code = train.main(["--env", "cartpole", "--seed", "5", "--no-progress", "--out", str(tmp_path / "r"), *sets(values)])
    err = capsys.readouterr().err
    assert code == 3 and "non-finite loss or parameters for agent seed 5, k=0, beta=1" in err
    assert "evaluation segment 0" in err
    assert not list((tmp_path / "r" / "checkpoint").glob("group-*"))  # no state was saved, the bad one least


# XLA's words when the GPU autotuner's trial of a copy ran out of memory (seen on an H100)
OOM = ("NOT_FOUND: All configs failed during profiling or were excluded from selection.\n"
       "EXECUTION FAILED: RESOURCE_EXHAUSTED: Out of memory while trying to allocate 38.16GiB with allocator GPU_0_bfc")


def test_groups_that_xla_finds_too_big_are_halved_until_they_fit(tmp_path, monkeypatch, capsys):
    config = make_config("cartpole", overrides={**TINY, "num_evals": 1})
    agents = agent_grid(config, {"k": [0, 1]}, seeds=2)
    real = runner._GroupRun.all
    tried = []

    def device_fits_one(self, agents):  # as if XLA needed more than the estimate
        tried.append(self.size)
        if self.size > 1:
            raise jax.errors.JaxRuntimeError(OOM)
        return real(self, agents)

    monkeypatch.setattr(runner._GroupRun, "all", device_fits_one)
    result = runner.run_agents(config, agents, tmp_path / "r")
    assert tried == [4, 2, 1] and result.groups == 4 and result.group_size == 1
    assert result.metrics["return"].shape == (4, 1)
    assert json.loads((tmp_path / "r" / "checkpoint" / "plan.json").read_text()) == {"agents_per_group": 1}
    assert "groups of 4 agents do not fit in the device's memory; trying groups of 2" in capsys.readouterr().err
    # a --chunk the user gave is not changed: a one-line refusal with XLA's reason
    with pytest.raises(MemoryTooSmall, match=r"groups of 2 agents do not fit .*RESOURCE_EXHAUSTED: Out of "
                                             r"memory .*; give a smaller --chunk"):
        runner.run_agents(config, agents, chunk=2)


def test_memory_plan_chunks_and_refuses_what_cannot_fit(monkeypatch):
    config = make_config("cartpole", overrides={**TINY, "buffer_size": 4000, "total_steps": 8000, "keep_terminal": 1000})
    trainer = make_trainer(config)
    per_agent = memory.agent_bytes(config, trainer)
    # the replay buffer keeps one uint8 frame per transition, and its kept terminal ones whole (frame_stack 2)
    frames = 4000 * 16 * 16 + 1000 * 2 * 16 * 16
    assert frames <= per_agent <= 1.5 * frames
    monkeypatch.setattr(memory, "device_memory_bytes", lambda: int(10.5 * per_agent / memory.MEMORY_FRACTION))
    assert memory.plan_group_size(config, trainer, 32, None) == 10
    assert memory.plan_group_size(config, trainer, 4, None) == 4
    assert memory.plan_group_size(config, trainer, 32, 3) == 3
    monkeypatch.setattr(memory, "device_memory_bytes", lambda: per_agent)
    with pytest.raises(MemoryTooSmall, match=r"one agent needs about .* GiB .*lower buffer_size"):
        memory.plan_group_size(config, trainer, 2, None)


def test_a_checkpoint_of_another_tree_is_refused_naming_what_differs(tmp_path):
    checkpoint.save(tmp_path / "old", {"params": np.zeros(3), "buffer": {"experience": np.zeros(2)}})
    like = {"params": np.zeros(3), "buffer": {"frames": np.zeros(2, np.uint8)}}
    with pytest.raises(checkpoint.Incompatible, match=r"another version.*buffer.*frames.*without --resume"):
        checkpoint.restore(tmp_path / "old", like)
    np.testing.assert_array_equal(checkpoint.restore(tmp_path / "old", {"params": np.zeros(3), "buffer": {"experience": np.ones(2)}})["params"], np.zeros(3))
