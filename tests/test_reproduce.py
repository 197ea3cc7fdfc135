"""The reproduction harness on one tiny env: its outputs, reruns that skip or resume, the probe.

One CLI run of cartpole with 2 seeds (six cells, six compiled programs and the probe's, about
a minute on a 2-core CPU) is shared by the tests; the resume and compile-ahead tests compile
one program more each.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import shutil

import jax
import numpy as np
import pytest

from conftest import TINY_DDQN, sets

from psrl_jax import checkpoint, experiment, report, reproduce, reproduction, runner, state_probe
from psrl_jax.agents import agent_hparams
from psrl_jax.config import DEFAULT_ALGO, make_config
from psrl_jax.report import statistics
from psrl_jax.report.claims import RETURN_RANGE, Claim, paper_claims
from psrl_jax.report.markdown import report as report_markdown
from psrl_jax.report.verdicts import verdict
from psrl_jax.run_folder import RunFolder

SETS = sets({**TINY_DDQN, "beta": 1.0})  # beta pinned: the psrl cell's rows name it
CELLS = ["true-state", "e2e", "psrl", "adqn", "repr-first", "policy-first"]


def _main(args) -> tuple[int, str]:
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = reproduce.main(args)
    return code, printed.getvalue()


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """-> (out folder, CLI arguments) of the shared run."""
    out = tmp_path_factory.mktemp("reproduce") / "results"
    args = ["--envs", "cartpole", "--seeds", "2", "--out", str(out), "--no-progress", *SETS]
    with pytest.MonkeyPatch.context() as patch:  # the trees without DAgger here: test_explain.py runs it
        patch.setattr(reproduction, "EXPLAIN_DAGGER", 0)
        code, printed = _main(args)
    assert code == 0, printed
    return out, args


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in (out / "cartpole").rglob("*") if p.is_file()}


def test_every_output_is_written(grid):
    out, _ = grid
    for cell in CELLS:
        assert (out / "cartpole" / cell / "summary.json").is_file(), cell
    rows = list(csv.DictReader(open(out / "cartpole" / "psrl" / "metrics.csv")))
    assert {(r["k"], r["beta"]) for r in rows} == {(k, b) for k in "0124" for b in ("0.0", "1.0")}
    assert {r["pretrain_frac"] for r in csv.DictReader(open(out / "cartpole" / "repr-first" / "metrics.csv"))} == \
        {"0.5", "0.25", "0.1"}
    for name in ("fig2_ddqn.png", "fig4_ablations_ddqn.png"):
        assert (out / "figures" / name).stat().st_size > 20_000, name
    assert not (out / "figures" / "fig3_ppo.png").exists()  # no PPO env ran
    timing = json.loads((out / "timing.json").read_text())["envs"]["cartpole"]
    assert list(timing["cells"]) == CELLS and all(c["status"] == "trained" for c in timing["cells"].values())
    assert timing["wall_s"] == pytest.approx(sum(c["wall_s"] for c in timing["cells"].values()) + timing["probe_s"]
                                            + timing["explain_s"])
    # Table 1 holds the mean and std over seeds of the probe's per-agent numbers
    (row,) = list(csv.DictReader(open(out / "table1.csv")))
    agents = json.loads((out / "cartpole" / "psrl" / "probe.json").read_text())["agents"]
    assert len(agents) == 4 and all(a["k"] == 0 and a["test_steps"] >= 16 for a in agents)  # 2 seeds x beta 0, 1
    e2e = [a["probe_mse"] for a in agents if a["beta"] == 0]
    psrl0 = [a["raw_mse"] for a in agents if a["beta"] > 0]
    assert float(row["e2e_probe_mean"]) == pytest.approx(np.mean(e2e))
    assert float(row["psrl0_std"]) == pytest.approx(np.std(psrl0))
    assert float(row["e2e_var_mean"]) == pytest.approx(np.mean([a["state_var"] for a in agents if a["beta"] == 0]))
    assert all(a["state_var"] > 0 for a in agents)  # the cart moves in every episode
    for e2e_agent in (a for a in agents if a["beta"] == 0):  # its g again, along PSRL-0's episodes of its seed
        mate = next(a for a in agents if a["beta"] > 0 and a["seed"] == e2e_agent["seed"])
        assert e2e_agent["on_psrl0_state_var"] == pytest.approx(mate["state_var"], rel=1e-6)  # the same states
    assert float(row["e2e_probe_on_psrl0_mean"]) == \
        pytest.approx(np.mean([a["on_psrl0_probe_mse"] for a in agents if a["beta"] == 0]))
    assert row["env"] == "cartpole" and row["n"] == "4" and float(row["paper_psrl0_mean"]) == 0.2
    table1_md = (out / "table1.md").read_text()
    assert "| CartPole | 4 | 2 |" in table1_md
    # and per dimension of s: the dimensions make up Table 1's MSE; each is the mean over PSRL-0's seeds
    dims = list(csv.DictReader(open(out / "table1_dims.csv")))
    assert [d["dimension"] for d in dims] == ["x", "x_dot", "theta", "theta_dot"] and {d["seeds"] for d in dims} == {"2"}
    assert np.mean([float(d["raw_mse_mean"]) for d in dims]) == pytest.approx(float(row["psrl0_mean"]))
    np.testing.assert_allclose([float(d["explained_std"]) for d in dims],
                               np.std([a["explained_dims"] for a in agents if a["beta"] > 0], 0), rtol=1e-9)
    assert "## PSRL-0's g per dimension of s" in table1_md and "| CartPole | theta_dot | 2 |" in table1_md
    report = (out / "report.md").read_text()
    assert [h for h in re.findall(r"^## (.+?)(?: \(|$)", report, re.M)] == \
        ["Summary"] + [experiment.TITLES[e] for e in experiment.ENVS] + ["Without the last-action marker", "Table 1",
                                                                           "Timing"]
    assert "on CartPole each frame also shows the action that led to it" in report  # the config's marker, stated
    verdict = r"\| (agrees|does not agree|inconclusive|no signal|not run) \|$"
    claims = [c for env in experiment.ENVS for part in paper_claims(env, DEFAULT_ALGO[env]).values()
              for c in part]
    assert len(re.findall(verdict, report, re.M)) == len(claims)  # every claim of every env has its verdict
    acrobot = report.split("## Acrobot")[1].split("## CartPole")[0]
    assert "Not run." in acrobot and set(re.findall(verdict, acrobot, re.M)) == {"not run"}
    # the two summaries count the verdicts of each env's tables: the paper's claims, the project's targets
    paper, targets = report.split("## Acrobot")[0].split("**Across envs**")[0].split("**The project's targets**")
    row = r"^\| (Acrobot|CartPole) \|.* \| ([^|]+) \|$"
    paper, targets = dict(re.findall(row, paper, re.M)), dict(re.findall(row, targets, re.M))
    assert (paper["Acrobot"], targets["Acrobot"]) == ("0 of 8 (8 not run)", "0 of 4 (4 not run)")
    assert len(re.findall(r"not run \|$", acrobot, re.M)) == 12
    cartpole = re.findall(verdict, report.split("## CartPole (")[1].split("## ")[0], re.M)
    assert cartpole and "not run" not in cartpole
    agreed = [int(re.match(r"(\d+) of", part)[1]) for part in (paper["CartPole"], targets["CartPole"])]
    assert sum(agreed) == cartpole.count("agrees")
    assert "| PSRL-0 | 1 | 2 |" in report  # across envs: one env ran, two seeds
    solved = re.search(r"PSRL-0 solves CartPole-v1 .*\| PSRL-0 final return ([\d.]+) \+- [\d.]+ \| (.+) \|", report)
    assert float(solved[1]) < 475 and solved[2] == "does not agree"  # 160 env steps: far from solved
    device = json.loads((out / "cartpole" / "psrl" / "summary.json").read_text())["device"]
    assert f"| **cartpole** | **all** | {device} |" in report  # each env's card, as envs may run on different ones


def test_a_rerun_skips_finished_cells(grid, monkeypatch):
    out, args = grid
    before = _mtimes(out)

    def refuse(*_, **__):
        raise AssertionError("a finished cell was trained or probed again")

    monkeypatch.setattr(runner, "run_agents", refuse)
    monkeypatch.setattr(state_probe, "probe_agents", refuse)
    (out / "report.md").unlink()
    code, printed = _main(args)
    assert code == 0 and printed.count("finished earlier: skipped") == 6
    assert _mtimes(out) == before
    assert (out / "report.md").is_file()  # the outputs are written again from the cells' files


def test_a_dry_run_says_what_a_run_would_do_and_writes_nothing(grid, tmp_path):
    out, args = grid
    before = _mtimes(out)
    code, printed = _main([*args, "--dry-run"])
    assert code == 0 and _mtimes(out) == before
    lines = printed.splitlines()
    assert [re.match(r"\[\d/6\] ([^:]+): cartpole / (\S+) / ddqn: (\d+) agent", line).groups() for line in lines[:6]] \
        == [("finished, skipped", cell, n) for cell, n in zip(CELLS, ("2", "2", "16", "2", "6", "6"))]
    assert lines[6:] == ["to train: 0 agent(s), 0 env steps in all"]
    fresh = tmp_path / "fresh"
    code, printed = _main([*(a if a != str(out) else str(fresh) for a in args), "--dry-run"])
    assert code == 0 and not fresh.exists()
    assert printed.count("] to train: cartpole / ") == 6 and printed.endswith("to train: 34 agent(s), 5,440 env steps in all\n")


def test_cells_picks_the_cells_to_run(grid, monkeypatch):
    out, args = grid
    summary = out / "cartpole" / "true-state" / "summary.json"
    kept = summary.read_text()
    summary.unlink()  # unfinished, but not picked: left as it is

    def refuse(*_, **__):
        raise AssertionError("a cell that was not picked was trained")

    monkeypatch.setattr(runner, "run_agents", refuse)
    try:
        code, printed = _main([*args, "--cells", "psrl,e2e"])
    finally:
        summary.write_text(kept)
    assert code == 0, printed
    assert re.findall(r"^\[(\d)/(\d)\] cartpole / (\S+):", printed, re.M) == [("1", "2", "e2e"), ("2", "2", "psrl")]


def test_an_unfinished_cell_is_resumed(grid):
    out, args = grid
    folder = out / "cartpole" / "true-state"
    metrics = (folder / "metrics.csv").read_text()
    (folder / "summary.json").unlink()  # as an interruption after the last checkpoint leaves it
    others = {p: t for p, t in _mtimes(out).items() if folder not in p.parents}
    code, printed = _main(args)
    assert code == 0 and printed.count("finished earlier: skipped") == 5 and "resuming" in printed
    assert (folder / "metrics.csv").read_text() == metrics and (folder / "summary.json").is_file()
    timing = json.loads((out / "timing.json").read_text())["envs"]["cartpole"]["cells"]
    assert timing["true-state"]["status"] == "resumed"
    assert {p: t for p, t in _mtimes(out).items() if p in others} == others


def test_a_cell_compiled_ahead_trains_as_one_compiled_in_turn(grid):
    """Every cell after the first compiled in a thread while the one before it trained; a cell
    trained alone, compiled in turn, gives the same metrics."""
    out, args = grid
    cells = json.loads((out / "timing.json").read_text())["envs"]["cartpole"]["cells"]
    assert [c["compiled_ahead"] for c in cells.values()][1:] == [True] * 5
    folder = out / "cartpole" / "e2e"
    metrics = (folder / "metrics.csv").read_text()
    shutil.rmtree(folder)
    code, printed = _main(args)
    assert code == 0 and printed.count("finished earlier: skipped") == 5
    assert json.loads((out / "timing.json").read_text())["envs"]["cartpole"]["cells"]["e2e"]["compiled_ahead"] is False
    assert (folder / "metrics.csv").read_text() == metrics


def test_the_probe_rollout_sees_the_final_evaluation(grid):
    """With the evaluation's key, the probe's episodes are the trainer's last evaluation: the
    parameters come back from the right checkpoint slot and g is read as the trainer reads it."""
    out, _ = grid
    folder = out / "cartpole" / "psrl"
    config = make_config(config_file=folder / "config.yaml")
    agents = [1, 6, 11]  # one of every few, so a wrong slot would show
    ts = checkpoint.restore(folder / "checkpoint" / "group-000" / f"evals-{config.num_evals:04d}")
    keys = jax.random.wrap_key_data(ts["eval_key"][np.array(agents)])
    keys = jax.vmap(lambda key: jax.random.fold_in(key, config.num_evals - 1))(keys)
    spec = json.loads((folder / "run.json").read_text())["agents"]
    hparams = jax.tree.map(lambda *x: np.stack(x), *[agent_hparams(config, spec[i]) for i in agents])
    collect = jax.jit(jax.vmap(state_probe.make_collect(config, config.eval_envs)))
    data = collect(RunFolder(folder).load_part(agents), hparams, keys)
    final = {int(r["agent"]): float(r["state_mse"]) for r in csv.DictReader(open(folder / "metrics.csv"))
             if r["eval"] == str(config.num_evals - 1)}
    for j, i in enumerate(agents):
        assert state_probe.raw_mse(*state_probe.pairs(data, j)) == pytest.approx(final[i], rel=1e-4)


def test_the_linear_probe_against_a_hand_fit():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(300, 3)) * [1.0, 30.0, 1e-3]  # scales an embedding may have
    a, b = rng.normal(size=(3, 4)), rng.normal(size=4)
    affine = g @ a + b
    assert state_probe.linear_probe(g[:200], affine[:200], g[200:], affine[200:]) < 1e-18
    s = np.sin(3 * g[:, :1] / g[:, :1].std()) + affine + 0.1 * rng.normal(size=(300, 4))
    x = np.column_stack([np.ones(200), g[:200]])  # by hand: the bias first
    w, residuals, *_ = np.linalg.lstsq(x, s[:200], rcond=None)
    held_out = np.mean((np.column_stack([np.ones(100), g[200:]]) @ w - s[200:]) ** 2)
    assert state_probe.linear_probe(g[:200], s[:200], g[200:], s[200:]) == pytest.approx(held_out, rel=1e-9)
    assert state_probe.linear_probe(g[:200], s[:200], g[:200], s[:200]) == pytest.approx(residuals.sum() / s[:200].size)
    assert held_out > 0.01  # the sine is not affine: a real residual


def test_the_scores_per_dimension_against_a_hand_computation():
    s = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 1.0], [2.0, 4.0, 1.0]])
    g = np.array([[1.0, 4.0, 0.0], [2.0, 2.0, 2.0], [3.0, 0.0, 1.0]])  # s + 1; s reversed; s_2 constant
    d = state_probe.dimension_scores(g, s)
    # by hand: var(s_0) = (1 + 0 + 1) / 3, var(s_1) = (4 + 0 + 4) / 3; MSE (1 + 1 + 1) / 3, (16 + 0 + 16) / 3, 2 / 3
    np.testing.assert_allclose(d["mse"], [1.0, 32 / 3, 2 / 3])
    np.testing.assert_allclose(d["var"], [2 / 3, 8 / 3, 0.0])
    np.testing.assert_allclose(d["explained"][:2], [1 - 1.5, 1 - 4.0])  # a shifted g tracks s, yet explains less than 0
    np.testing.assert_allclose(d["corr"][:2], [1.0, -1.0])
    assert np.isnan(d["explained"][2]) and np.isnan(d["corr"][2])  # nothing to explain in a constant s_2


def test_verdicts_follow_the_numbers():
    def curves(**returns):
        return {"env": "cartpole", "curves": {m: {"return": np.array(r, float)} for m, r in returns.items()},
                "probe": None}

    claim = Claim("x", [("better", "PSRL-0", "E2E")])
    assert verdict(claim, curves(**{"PSRL-0": [[5, 9], [6, 10]], "E2E": [[1, 2], [2, 3]]}))[0] == "agrees"
    assert verdict(claim, curves(**{"PSRL-0": [[5, 9], [1, 2]], "E2E": [[1, 2], [5, 9]]}))[0] == \
        "does not agree"  # within two standard errors
    assert verdict(claim, curves(**{"PSRL-0": [[5, 9]]})) == ("not run", "no run of E2E")
    either = Claim("x", [("better", "E2E", "PSRL-0"), ("comparable", "E2E", "PSRL-0")], any_of=True)
    assert verdict(either, curves(**{"PSRL-0": [[5, 9], [1, 2]], "E2E": [[1, 2], [5, 9]]}))[0] == "agrees"
    comparable = Claim("x", [("comparable", "E2E", "true-state")])
    flat = curves(**{"E2E": [[-200, -200], [-200, -200]], "true-state": [[-200, -200], [-200, -200]]})
    assert verdict(comparable, flat) == ("no signal", "AUC E2E -200 +- 0 vs true-state -200 +- 0: "
                                                                "every evaluation -200")  # neither learned
    # CartPole's margin is 47.7: equal within it, apart beyond it, or too few seeds to tell
    assert verdict(comparable, curves(**{"E2E": [[405], [415]], "true-state": [[410], [420]]}))[0] == "agrees"
    assert verdict(comparable, curves(**{"E2E": [[300], [302]], "true-state": [[400], [402]]}))[0] == "does not agree"
    assert verdict(comparable, curves(**{"E2E": [[100], [500]], "true-state": [[120], [480]]}))[0] == "inconclusive"
    no_gain = Claim("x", [("not_better", "PSRL-1", "PSRL-0")])
    assert verdict(no_gain, curves(**{"PSRL-1": [[100], [102]], "PSRL-0": [[300], [302]]}))[0] == "agrees"
    assert verdict(no_gain, curves(**{"PSRL-1": [[400], [402]], "PSRL-0": [[300], [302]]}))[0] == "does not agree"


def test_two_stage_methods_are_scored_after_their_switch():
    """Evaluations at 25, 50, 75 and 100 of 100 env steps, the switch at 50%: the two after it count."""
    steps = np.array([25.0, 50.0, 75.0, 100.0])
    data = {"env": "cartpole", "total_steps": 100, "probe": None, "curves": {
        "PSRL-0": {"return": np.array([[100, 200, 400, 500], [110, 210, 410, 500]], float), "env_steps": steps},
        "policy-first 50%": {"return": np.array([[400, 480, 300, 350], [410, 490, 310, 360]], float),
                             "env_steps": steps, "switch": 0.5}}}
    holds, numbers = verdict(Claim("x", [("better", "PSRL-0", "policy-first 50%")]), data)
    assert holds == "agrees"  # over all four the pretraining on s would lift policy-first above
    assert "after the switch at 50%: AUC PSRL-0 452.5 +- 2.5 vs policy-first 50% 330 +- 5" in numbers
    assert "final 500 +- 0 vs 355 +- 5" in numbers


def test_the_equivalence_test_against_a_hand_computation():
    """x = 1..4, y = 2..5: difference -1, standard error sqrt(2 * 5/12) = 0.9129, Welch's 6 degrees of
    freedom; t(0.95, 6) = 1.943 (a t table) puts the 90% interval at -1 +- 1.774 = (-2.774, 0.774)."""
    x, y = np.arange(1.0, 5.0), np.arange(2.0, 6.0)
    diff, se, df = statistics.welch(x, y)
    assert (diff, se, df) == pytest.approx((-1.0, 0.91287, 6.0), rel=1e-4)
    assert statistics.difference_bounds(x, y) == pytest.approx((-2.774, 0.774), abs=1e-3)
    assert statistics.equivalence(x, y, 3.0) == "equal"
    assert statistics.equivalence(x, y, 2.0) == "inconclusive"  # -2.774 is outside, and -1 is within 2 se
    assert statistics.equivalence(x, y, 1.0, one_sided=True) == "equal"  # x has no advantage of 1 or more
    assert statistics.equivalence(x + 10, y, 1.0) == "differ"


def test_the_interquartile_mean_and_its_interval():
    assert statistics.iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # the mean of 3, 4, 5, 6
    assert statistics.iqm_interval([np.full(8, 3.0)]) == (3.0, 3.0, 3.0)
    runs = [np.arange(8.0), np.arange(8.0) + 100]  # two envs: each resample keeps 8 seeds of each
    middle, low, high = statistics.iqm_interval(runs)
    assert middle == pytest.approx(statistics.iqm(np.concatenate(runs))) and low <= middle <= high
    assert 4 <= low and high <= 103  # the middle half always holds values of both envs


@pytest.mark.parametrize("env", [e for e in experiment.ENVS if e != "reacher"])  # MJX compiles for 36 s on CPU
def test_the_return_range_starts_at_a_random_policys_return(env):
    """The low end of each env's return range against 256 episodes of uniformly random actions, stepped
    here in a plain scan of the env's own reset and step (Reacher's passes too, more slowly)."""
    episode_env = make_config(env).make_env(pixels=False)
    space, steps = episode_env.action_space(), int(episode_env.default_params.max_steps_in_episode)

    def episode(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = episode_env.reset(k_reset)

        def step(carry, k):
            state, alive, total = carry
            k_act, k_env = jax.random.split(k)
            if hasattr(space, "n"):
                action = jax.random.randint(k_act, (), 0, space.n)
            else:
                action = jax.random.uniform(k_act, space.shape, minval=space.low, maxval=space.high)
            _, state, reward, terminated, truncated, _ = episode_env.step(k_env, state, action)
            return (state, alive * (1 - (terminated | truncated)), total + alive * reward), None

        return jax.lax.scan(step, (state, 1.0, 0.0), jax.random.split(k_run, steps))[0][2]

    returns = np.asarray(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.key(7), 256)))
    low, high = RETURN_RANGE[env]
    assert returns.max() <= high
    assert abs(returns.mean() - low) <= 4 * returns.std() / 16 + 0.5


def test_table1_verdicts_follow_the_numbers():
    def probed(psrl0, e2e_probe):
        rows = [{"k": 0, "beta": 1.0, "raw_mse": m, "probe_mse": m} for m in psrl0] + \
            [{"k": 0, "beta": 0.0, "raw_mse": 1e3, "probe_mse": m} for m in e2e_probe]
        return {"curves": {}, "probe": rows}

    at_most = Claim("x", [("at_most", "psrl0", 0.2)])
    assert verdict(at_most, probed([0.1, 0.2], [1, 1]))[0] == "agrees"  # mean 0.15
    assert verdict(at_most, probed([0.2, 0.3], [1, 1]))[0] == "does not agree"
    tenfold = Claim("x", [("tenfold_lower_mse", "psrl0", "e2e_probe")])
    assert verdict(tenfold, probed([0.01, 0.02], [1.0, 1.1]))[0] == "agrees"  # 10 x 0.015 << 1.05
    assert verdict(tenfold, probed([0.2, 0.3], [1.0, 1.1]))[0] == "does not agree"  # 4.2 x only
    assert verdict(tenfold, {"curves": {}, "probe": None}) == ("not run", "no Table 1")


def test_the_timing_table_lists_envs_in_the_papers_order():
    """Envs run or merged in any order (here the reverse) are timed in the paper's order, with the sum."""
    cell = {"status": "trained", "agents": 2, "compile_s": 1.0, "run_s": 2.0, "wall_s": 3.0}
    timing = {"envs": {env: {"cells": {"psrl": cell}, "probe_s": 0.5, "wall_s": 3.5} for env in reversed(experiment.ENVS)}}
    text = report_markdown({}, [], timing)
    assert re.findall(r"^\| \*\*(\S+)\*\* \| \*\*all\*\* \|", text, re.M) == list(experiment.ENVS)
    assert text.rstrip().endswith("| **all envs** | | | | | | **21.0** |")


def test_a_changed_experiment_is_refused(grid, capsys):
    out, args = grid
    assert reproduce.main([*args, "--total-steps", "192"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"error: .*true-state holds a run of another experiment \(total_steps 160 there, 192 now\)"
                        r"; delete it or choose another --out", err)
    # when to save, and whether the GPU's kernels sum in a fixed order, are not the experiment
    code, printed = _main([*args, "--set", "checkpoint_every=1", "--set", "deterministic=true"])
    assert code == 0 and printed.count("finished earlier: skipped") == 6


def test_a_grid_run_in_two_parts_merges_into_the_grid_run_whole(grid, tmp_path, capsys):
    """The grid's cells split between two folders (as two machines would leave them), merged into a
    third: the same cells, timing, Table 1 and report as the grid's own folder."""
    out, _ = grid
    parts = {"a": ["true-state", "e2e", "psrl"], "b": ["adqn", "repr-first", "policy-first"]}
    for part, cells in parts.items():
        (tmp_path / part).mkdir()
        shutil.copy(out / "timing.json", tmp_path / part)
        for cell in cells:
            shutil.copytree(out / "cartpole" / cell, tmp_path / part / "cartpole" / cell)
    (tmp_path / "b" / "cartpole" / "psrl").mkdir()  # unfinished (no summary.json): not merged
    merged = tmp_path / "merged"
    code, printed = _main(["--merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(merged), "--dry-run"])
    assert code == 0 and not merged.exists()
    assert printed == (f"would merge 6 cell(s) into {merged}/: cartpole/true-state, cartpole/e2e, cartpole/psrl, "
                       "cartpole/adqn, cartpole/repr-first, cartpole/policy-first\n")
    code, printed = _main(["--merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(merged)])
    assert code == 0, printed
    assert printed.startswith("merged 6 cell(s) (cartpole/true-state, cartpole/e2e, cartpole/psrl, cartpole/adqn,")
    for cell in CELLS:
        for name in ("metrics.csv", "summary.json", "config.yaml"):
            assert (merged / "cartpole" / cell / name).read_bytes() == (out / "cartpole" / cell / name).read_bytes()
    assert json.loads((merged / "timing.json").read_text()) == json.loads((out / "timing.json").read_text())
    report.write_results(out)  # the whole grid's, from its files as they are now
    for name in ("table1.csv", "table1_dims.csv", "report.md"):
        assert (merged / name).read_text() == (out / name).read_text(), name

    capsys.readouterr()
    assert reproduce.main(["--merge", str(tmp_path / "a"), "--out", str(merged)]) == 2  # cells merged already
    assert capsys.readouterr().err == (f"error: --merge: cartpole/true-state is in {merged / 'cartpole' / 'true-state'}"
                                       f" and in {tmp_path / 'a'}; delete one of them\n")
    config = tmp_path / "b" / "cartpole" / "adqn" / "config.yaml"
    shutil.rmtree(merged / "cartpole" / "adqn")
    # a config written before a key was added (here deterministic) holds that key's default
    config.write_text(config.read_text().replace("deterministic: false\n", ""))
    assert "deterministic" not in config.read_text()
    assert reproduce.main(["--merge", str(tmp_path / "b"), "--out", str(merged), "--cells", "adqn"]) == 0
    shutil.rmtree(merged / "cartpole" / "adqn")
    config.write_text(config.read_text().replace("gamma: 0.99", "gamma: 0.9"))
    before = sorted(merged.rglob("*"))
    assert reproduce.main(["--merge", str(tmp_path / "b"), "--out", str(merged), "--cells", "adqn"]) == 2
    assert "error: --merge: cartpole's cells ran other experiments (gamma 0.99 in true-state, 0.9 in adqn)" \
        in capsys.readouterr().err
    assert sorted(merged.rglob("*")) == before  # refused before anything was copied


def _auc_final(folder) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """By hand from a one-method cell's metrics.csv: -> (AUC per seed, final return per seed)."""
    rows = list(csv.DictReader(open(folder / "metrics.csv")))
    returns = np.array([[float(r["return"]) for r in rows if r["agent"] == agent]
                        for agent in sorted({r["agent"] for r in rows})])
    return returns.mean(1), returns[:, -1]


def test_the_grid_without_the_marker_is_reported_beside_the_marked_one(grid, tmp_path):
    out, _ = grid
    copy = tmp_path / "results"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("checkpoint"))
    code, printed = _main(["--unmarked", "--cells", "true-state", "--seeds", "2", "--out", str(copy),
                           "--no-progress", *SETS])
    assert code == 0, printed
    assert "last_action: false" in (copy / "unmarked" / "cartpole" / "true-state" / "config.yaml").read_text()
    assert "last_action: true" in (copy / "cartpole" / "true-state" / "config.yaml").read_text()
    assert not (copy / "unmarked" / "cartpole" / "psrl").exists()  # the cells asked for alone
    assert "without the last-action marker" in (copy / "unmarked" / "report.md").read_text()  # its own report
    report = (copy / "report.md").read_text()
    section = report.split("## Without the last-action marker\n")[1].split("\n## ")[0]
    numbers = [_auc_final(folder / "cartpole" / "true-state") for folder in (copy, copy / "unmarked")]
    row = " | ".join(f"{v.mean():.4g} +- {v.std():.4g}" for pair in numbers for v in pair)
    assert f"| true-state | {row} |" in section
    assert "| PSRL-0 |" not in section and "| E2E |" not in section  # not run without the marker
    verdicts = re.findall(r"^\| .+ \| (agrees|does not agree|inconclusive|no signal|not run) \| "
                          r"(agrees|does not agree|inconclusive|no signal|not run) \|$", section, re.M)
    assert len(verdicts) == sum(map(len, paper_claims("cartpole", "ddqn").values()))
    # "clear advantage in the knowledge of true state": true-state against PSRL-0, which did not run unmarked
    truth = re.search(r"^\| in this domain there is a clear advantage in the knowledge of true state \| (.+) \| (.+) \|$",
                      section, re.M)
    assert truth[1] != "not run" and truth[2] == "not run"


@pytest.mark.parametrize("args,message", [
    (["--unmarked", "--envs", "acrobot"], "--unmarked: acrobot's config shows no last-action marker"),
    (["--unmarked", "--set", "last_action=true"], "--unmarked sets last_action=false itself"),
    (["--envs", "cartpole,pong"], "unknown env 'pong'; valid envs: cartpole, cartpole-continuous"),
    (["--envs", ""], "unknown env ''"),
    (["--seeds", "0"], "--seeds must be >= 1; got 0"),
    (["--set", "method=e2e"], "--set method=... does not apply: reproduce runs every method"),
    (["--set", "lrate=0.1"], "unknown config key 'lrate'"),
    (["--cells", "psrl,ppo"], "unknown cell 'ppo'; valid cells: true-state, e2e, adqn, appo, psrl"),
    (["--cells", "appo"], "none of the cells appo is one of cartpole's (true-state, e2e, psrl, adqn,"),
    (["--merge", "elsewhere", "--seeds", "2"], "--merge trains nothing: it takes --envs, --cells and --out, not"),
    (["--merge", "elsewhere"], "--merge: elsewhere is not a folder"),
    (["--merge", ".", "--cells", "ppo"], "unknown cell 'ppo'; valid cells: "),
])
def test_bad_input_exits_with_a_one_line_error(args, message, capsys, tmp_path):
    assert reproduce.main(["--envs", "cartpole", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
    assert re.search(re.escape(message), err), err
    assert not any(tmp_path.iterdir())  # refused before anything was written
