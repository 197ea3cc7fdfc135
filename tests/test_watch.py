"""Reading a trained run back: psrl_jax.watch (an agent's episode, replayed in Gymnasium's
CartPole-v1) and psrl_jax.probe's report (how well g reads each dimension of the state).

The pixel run is conftest's TINY_DDQN_LONG, as the resume test's, so where both run in one worker
its programs come from the compilation cache; the true-state run is a small MLP.
"""

from __future__ import annotations

import json
import shutil

import gymnasium
import jax
import numpy as np
import pytest
from PIL import Image

from conftest import TINY_DDQN_LONG, sets

from psrl_jax.envs import pictures
from psrl_jax import checkpoint, probe, train, watch
from psrl_jax.run_folder import RunFolder

SETS = sets({**TINY_DDQN_LONG, "beta": 1.0})  # beta pinned: the labels name it


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """-> {method: run folder} of a finished psrl and true-state run, 2 seeds each."""
    folders = {}
    for method in ("psrl", "true-state"):
        out = tmp_path_factory.mktemp("watch") / method
        assert train.main(["--env", "cartpole", "--method", method, "--seeds", "2", "--no-progress", *SETS,
                           "--out", str(out)]) == 0
        folders[method] = out
    return folders


def _replay_in_gymnasium(ep):
    """Step Gymnasium's CartPole-v1 from each recorded state with the recorded action: the next
    recorded state, the reward and the episode's end must be Gymnasium's."""
    env = gymnasium.make("CartPole-v1").unwrapped
    env.reset(seed=0)
    T = len(ep["s"])
    for t in range(T):
        env.state = ep["s"][t].astype(np.float64)
        obs, reward, terminated, _, _ = env.step(int(ep["action"][t]))
        assert reward == ep["reward"][t]
        if t < T - 1:
            np.testing.assert_allclose(ep["s"][t + 1], obs, rtol=1e-4, atol=1e-5, err_msg=f"step {t}")
            assert not terminated, f"Gymnasium ended the episode at step {t}, the recording at {T - 1}"
    assert terminated or T == 500


def _gif_ms(path) -> int:
    gif = Image.open(path)
    total = 0
    for i in range(gif.n_frames):
        gif.seek(i)
        total += gif.info["duration"]
    return total


def _label_strip(gif, i) -> np.ndarray:
    """The pixels below frame i's enlarged 16 x 16 frame (scale 4), where its label is."""
    gif.seek(i)
    return np.asarray(gif.convert("L"))[pictures.GAP + 16 * 4:]


@pytest.mark.parametrize("method", ["psrl", "true-state"])
def test_the_watched_episode_is_a_cartpole_episode_and_every_file_is_written(runs, method, capsys):
    out = runs[method] / "seen"
    assert watch.main([str(runs[method]), "--agent", "1", "0", "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for agent in (0, 1):
        stem = out / f"agent-{agent:03d}"
        with np.load(stem.with_suffix(".npz")) as data:
            ep = {k: data[k] for k in data.files}
        T = len(ep["s"])
        assert T >= 8 and ep["frames"].shape == (T, 16, 16) and ep["g"].shape == (T, 4)
        _replay_in_gymnasium(ep)
        assert f"agent {agent}: return {T:g} in {T} steps" in printed
        gif = Image.open(stem.with_suffix(".gif"))
        assert gif.n_frames == T  # every frame's label differs (PIL merges repeated frames)
        assert _gif_ms(stem.with_suffix(".gif")) == 40 * T
        first, last = _label_strip(gif, 0), _label_strip(gif, T - 1)
        assert first.max() > first.min() and not np.array_equal(first, last)  # text, and not the same text
        assert len({f.tobytes() for f in ep["frames"]}) > T // 2  # the frames move
        assert Image.open(stem.with_suffix(".png")).size[0] > 0
        assert np.isfinite(ep["g"]).all() == (method == "psrl")  # only PSRL has a state predictor
    assert ("MSE of g" in printed) == (method == "psrl")


def test_an_unfinished_run_is_watched_and_probed_from_its_last_checkpoint(runs, tmp_path, capsys):
    """The finished run's folder as a run stopped after 5 of its 8 evaluations would leave it (no
    summary.json; the last checkpoint's files named for evaluation 5, holding the final state)."""
    finished, unfinished = runs["psrl"], tmp_path / "unfinished"
    shutil.copytree(finished, unfinished, ignore=shutil.ignore_patterns("summary.json", "seen", "watch*"))
    group = unfinished / "checkpoint" / "group-000"
    (group / "evals-0008").rename(group / "evals-0005")
    (group / "evals-0008.npz").rename(group / "evals-0005.npz")
    (group / "progress.json").write_text(json.dumps({"evals_done": 5}))
    for run in (finished, unfinished):
        assert watch.main([str(run), "--agent", "1", "--out", str(run / "watch-1")]) == 0
    printed = capsys.readouterr().out
    assert printed.count("agent 1 (after 5 of 8 evaluations: the run has not finished): return ") == 1
    for name in ("frames", "s", "g", "action", "reward"):  # the same agent, so the same episode
        np.testing.assert_array_equal(*(np.load(run / "watch-1" / "agent-001.npz")[name] for run in (finished, unfinished)))
    assert probe.main([str(unfinished), "--episodes", "1", "--out", str(tmp_path / "p.json")]) == 0
    assert "agent 0 (seed=0, K=0, beta=1, after 5 of 8 evaluations: the run has not finished): MSE" in \
        capsys.readouterr().out
    assert [a["evals_done"] for a in json.loads((tmp_path / "p.json").read_text())["agents"]] == [5, 5]
    shutil.rmtree(group)  # no checkpoint yet
    assert watch.main([str(unfinished)]) == 2
    assert capsys.readouterr().err == (f"error: {unfinished} has no checkpoint of agent 0 yet to read the parameters "
                                       "from: training has not reached it\n")


def test_a_checkpoint_replaced_while_it_is_read_is_read_again(runs, tmp_path, monkeypatch):
    """A run still training may write its next checkpoint and delete the one being read: the
    parameters then come from the new one."""
    run = tmp_path / "training"
    shutil.copytree(runs["psrl"], run, ignore=shutil.ignore_patterns("seen", "watch*"))
    group = run / "checkpoint" / "group-000"
    expected = RunFolder(run).load_part([0, 1])
    restore = checkpoint.restore_part

    def replaced_meanwhile(path, part):
        if path.name == "evals-0008":  # the run saves evaluation 9's checkpoint, then deletes 8's
            (group / "evals-0008").rename(group / "evals-0009")
            (group / "progress.json").write_text(json.dumps({"evals_done": 9}))
            raise FileNotFoundError(path)
        return restore(path, part)

    monkeypatch.setattr(checkpoint, "restore_part", replaced_meanwhile)
    got = RunFolder(run).load_part([0, 1])
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(got)):
        np.testing.assert_array_equal(a, b)


def test_bad_input_gets_one_line_that_names_the_problem(runs, tmp_path, capsys):
    cases = [([str(tmp_path)], "holds no run"),
             ([str(runs["psrl"]), "--agent", "2"], "it has agents 0 to 1"),
             ([str(runs["psrl"]), "--scale", "0"], "--scale must be >= 1")]
    for args, message in cases:
        assert watch.main(args) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_the_probe_report_scores_every_dimension_of_the_asked_agents(runs, tmp_path, capsys):
    out = tmp_path / "report.json"
    assert probe.main([str(runs["psrl"]), "--agent", "1", "--episodes", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["state_names"] == ["x", "x_dot", "theta", "theta_dot"] and report["episodes"] == 2
    (row,) = report["agents"]
    assert row["agent"] == 1 and row["label"] == "seed=1, K=0, beta=1"
    mse, var = np.array(row["raw_mse_dims"]), np.array(row["state_var_dims"])
    assert row["test_steps"] >= 2 * 8  # two CartPole episodes of at least 8 steps
    np.testing.assert_allclose(mse.mean(), row["raw_mse"], rtol=1e-9)  # the dimensions make up the whole
    np.testing.assert_allclose(row["explained_dims"], 1 - mse / var, rtol=1e-9)
    assert all(-1 <= c <= 1 for c in row["corr_dims"])
    assert f"agent 1 (seed=1, K=0, beta=1): MSE {row['raw_mse']:.4g}" in printed
    assert all(f"  {name} " in printed for name in report["state_names"]) and f"wrote {out}" in printed


def test_the_probe_refuses_bad_input_in_one_line(runs, tmp_path, capsys):
    cases = [([str(tmp_path)], "holds no run"),
             ([str(runs["psrl"]), "--agent", "0", "5"], "no agent 5"),
             ([str(runs["psrl"]), "--episodes", "0"], "--episodes must be >= 1"),
             ([str(runs["true-state"])], "no state predictor g to probe; methods with g: psrl, e2e-bottleneck")]
    for args, message in cases:
        assert probe.main(args) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
