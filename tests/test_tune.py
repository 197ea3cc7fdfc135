"""Tuning: the same sweep for every method, the choice by AUC recomputed from the sweeps' own metrics,
the chosen values written into a config's methods: section, and the psrl cell's E2E-(K+n) agents
taking the e2e-bottleneck method's values.

One tiny tune of two methods on CartPole (1 seed, 12 agents, two programs) is shared.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
from collections import defaultdict

import numpy as np
import pytest
from conftest import TINY_DDQN, sets

from psrl_jax import config as config_module, tune, tuning
from psrl_jax.agents import stacked_hparams
from psrl_jax.config import committed_configs, load_yaml, make_config
from psrl_jax.experiment import TUNE_BASE_SEED, cell_agents, cells
from psrl_jax.run_folder import RunFolder

METHODS = "e2e-bottleneck,psrl"


def _main(args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = tune.main(args)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def own_configs(tmp_path, monkeypatch):
    """The committed configs copied to tmp_path/configs, read and written there."""
    folder = tmp_path / "configs"
    folder.mkdir()
    for env, path in committed_configs().items():
        (folder / f"{env}.yaml").write_text(path.read_text())
    for module in (config_module, tuning, tune):
        monkeypatch.setattr(module, "env_config_path", lambda env: folder / f"{env}.yaml")
    return folder


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """-> (out folder, CLI arguments) of the shared tune."""
    out = tmp_path_factory.mktemp("tune") / "tuning"
    args = ["--envs", "cartpole", "--methods", METHODS, "--seeds", "1", "--out", str(out), "--no-progress",
            *sets(TINY_DDQN)]
    code, printed, err = _main(args)
    assert code == 0, printed + err
    return out, args


def test_every_method_gets_the_same_sweep_around_the_configs_values():
    for env in ("cartpole", "pendulum", "mountaincar"):
        for method in tuning.tuned_methods(make_config(env).algo):
            config = tuning.top_level(env, method)
            grid = tuning.tuning_grid(config)
            lr = config.lr
            assert grid["lr"] == [float(f"{lr / 3:.3g}"), lr, float(f"{3 * lr:.3g}")]
            (key,) = set(grid) - {"lr"}
            if method == "psrl":
                assert grid["beta"] == [config.beta, 100.0 if config.beta == 1 else 1.0]
            elif config.algo == "ddqn":
                assert grid["eps_decay_steps"] == [config.eps_decay_steps, 4 * config.eps_decay_steps]
            else:
                assert grid["ent_coef"] == [0.0, 0.01]
            assert len(grid[key]) == 2
    assert tuning.tuned_methods("ppo") == ["true-state", "e2e", "e2e-bottleneck", "appo", "psrl"]


def test_a_tie_keeps_the_committed_point():
    def rows(auc, final):  # one seed per point of a 2 x 2 grid: every AUC as given
        return [{"lr": lr, "beta": beta, "final_return": final.get((lr, beta), -200.0), "auc": auc.get((lr, beta), -200.0),
                 "final_state_mse": 0.0} for lr in (1e-4, 3e-4) for beta in (1.0, 100.0)]
    committed = {"lr": 3e-4, "beta": 1.0}
    flat = tuning.by_auc(rows({}, {}), ["lr", "beta"], committed)  # nothing learned anywhere
    assert {k: flat[0][k] for k in committed} == committed
    tied = tuning.by_auc(rows({(1e-4, 100.0): -150.0, (3e-4, 100.0): -150.0}, {(3e-4, 100.0): -120.0}),
                         ["lr", "beta"], committed)  # a tie between two others: the higher final return
    assert [(p["lr"], p["beta"]) for p in tied[:3]] == [(3e-4, 100.0), (1e-4, 100.0), (3e-4, 1.0)]


def test_the_choice_is_the_best_mean_auc_recomputed_from_each_sweeps_metrics(tuned):
    out, _ = tuned
    result = json.loads((out / tuning.TUNING_FILE).read_text())
    for method in METHODS.split(","):
        folder = RunFolder(out / "cartpole" / method)
        agents = folder.read_agents()
        assert sorted({a["seed"] for a in agents}) == [TUNE_BASE_SEED]
        keys = list(result["envs"]["cartpole"][method]["grid"])
        returns = defaultdict(list)  # agent -> its evaluation returns, from metrics.csv
        with open(folder.metrics_file) as f:
            for row in csv.DictReader(f):
                returns[int(row["agent"])].append(float(row["return"]))
        auc = {tuple(agents[i][k] for k in keys): np.mean(r) for i, r in returns.items()}
        assert len(auc) == 6
        best = max(auc, key=auc.get)
        entry = result["envs"]["cartpole"][method]
        assert auc[tuple(entry["chosen"][k] for k in keys)] == pytest.approx(auc[best])
        assert entry["points"][0]["auc_mean"] == pytest.approx(auc[best])
    methods_yaml = load_yaml(out / "cartpole-methods.yaml")["methods"]
    assert methods_yaml == {m: result["envs"]["cartpole"][m]["chosen"] for m in METHODS.split(",")}


def test_a_rerun_reads_the_finished_sweeps_back_and_trains_nothing(tuned, monkeypatch, own_configs):
    out, args = tuned
    from psrl_jax import programs, runner

    for method in METHODS.split(","):  # as a sweep comes back from another machine: its files, no checkpoints
        shutil.rmtree(out / "cartpole" / method / "checkpoint")
    monkeypatch.setattr(programs, "_jitted", lambda *a: pytest.fail("a finished sweep was compiled again"))
    monkeypatch.setattr(runner, "run_agents", lambda *a, **k: pytest.fail("a finished sweep was run again"))
    before = (out / tuning.TUNING_FILE).read_text()
    code, printed, err = _main([*args, "--write-configs"])
    assert code == 0, printed + err
    assert "finished earlier: read" in printed and (out / tuning.TUNING_FILE).read_text() == before
    chosen = json.loads(before)["envs"]["cartpole"]
    text = (own_configs / "cartpole.yaml").read_text()
    assert "# frames fix s_{t-1}; the marker gives the last push" in text  # its comments are kept
    for method in METHODS.split(","):
        config = make_config("cartpole", overrides={"method": method})
        for key, value in chosen[method]["chosen"].items():
            assert getattr(config, key) == pytest.approx(value), (method, key)


def test_the_psrl_cells_e2e_agents_train_with_the_e2e_bottleneck_methods_values(own_configs):
    path = own_configs / "cartpole.yaml"
    tuning.write_section(path, {"e2e-bottleneck": {"lr": 2.0e-3, "eps_decay_steps": 80000}, "psrl": {"lr": 7.0e-4}})
    tuning.write_section(path, {"e2e-bottleneck": {"lr": 3.0e-3}, "psrl": {"lr": 7.0e-4}})  # replaced, not added
    assert load_yaml(path)["methods"] == {"e2e-bottleneck": {"lr": 3.0e-3}, "psrl": {"lr": 7.0e-4}}
    (psrl,) = [c for c in cells("cartpole", {}) if c.name == "psrl"]
    agents = cell_agents(psrl, 2)
    assert {(a["beta"], a["lr"]) for a in agents} == {(0.0, 3.0e-3), (psrl.config.beta, 7.0e-4)}
    hp = stacked_hparams(psrl.config, agents)
    np.testing.assert_allclose(hp.lr, [3.0e-3 if a["beta"] == 0 else 7.0e-4 for a in agents], rtol=1e-6)
    tuning.write_section(path, {"e2e-bottleneck": {"target_every": 500}})
    with pytest.raises(config_module.ConfigError, match="share its program.*target_every"):
        cells("cartpole", {})


@pytest.mark.parametrize("args, message", [
    (["--envs", "cartpole", "--methods", "appo"], "cartpole (ddqn) tunes true-state, e2e, e2e-bottleneck, adqn, psrl"),
    (["--envs", "cartpole", "--set", "method=e2e"], "--set method=... does not apply"),
    (["--envs", "cartpole", "--seeds", "0"], "--seeds must be >= 1"),
    (["--envs", "cartpol"], "unknown env 'cartpol'"),
])
def test_bad_input_exits_with_a_one_line_error(args, message, tmp_path):
    code, _, err = _main([*args, "--out", str(tmp_path / "t"), "--dry-run"])
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "t").exists()


def test_a_dry_run_plans_each_sweep_and_writes_nothing(tmp_path):
    code, printed, _ = _main(["--envs", "pendulum", "--out", str(tmp_path / "t"), "--dry-run"])
    assert code == 0 and not (tmp_path / "t").exists()
    lines = printed.strip().splitlines()
    assert [line.split(" -> ")[0] for line in lines] == [f"pendulum / {m}" for m in tuning.tuned_methods("ppo")]
    assert all("18 agent(s)" in line for line in lines)
