"""psrl_jax.explain: sensitivity, policy maps and distilled trees, checked on hand-made policies whose
rule is known (true-state CartPole: push right when theta_dot > 0, DDQN; a force of theta_dot's sign,
PPO), on a tiny trained PSRL run end to end (the trees acting on g(o) from pixels against the same
trees stepped by hand), in the reproduction's report, and on bad input.
"""

from __future__ import annotations

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_DDQN, sets
from PIL import Image

import psrl_jax
from psrl_jax import experiment, explain, explanation, reproduction, train
from psrl_jax.agents import agent_hparams
from psrl_jax.config import ConfigError, make_config
from psrl_jax.decision_tree import Tree, fit_tree, predict, stack_trees, tree_arrays, tree_rules
from psrl_jax.distillation import tree_nodes
from psrl_jax.policy import Policy
from psrl_jax.report.distilled import distilled_section, distilled_table
from psrl_jax.report.read import read_env
from psrl_jax.run_folder import ResultsFolder
from psrl_jax.sensitivity import sensitivity
from psrl_jax.trainers import make_trainer

SLOPE = 2.0  # DDQN: Q(push right) - Q(push left) = SLOPE * theta_dot (raw units)
THETA_DOT = 3  # its index in CartPole's state


def _hand_made(env: str) -> Policy:
    """A true-state agent of `env` (cartpole: DDQN; cartpole-continuous: PPO) with its head set by hand.
    DDQN: two ReLU units carry SLOPE * theta_dot and its negative to Q(push right) and Q(push left), so the
    greedy action is push right exactly where theta_dot > 0. PPO: the mean force is tanh(tanh(20 theta_dot)),
    of theta_dot's sign."""
    config = make_config(env, overrides={"method": "true-state", "hidden": 16})
    agent = {"seed": 0, "k": 0, "beta": 0.0}
    hparams = agent_hparams(config, agent)
    shapes = jax.eval_shape(make_trainer(config).fresh, jax.random.key(0), hparams).params
    p = jax.tree.map(lambda x: np.zeros(x.shape, np.float32), shapes)["params"]
    scale = config.scale_for(4)[THETA_DOT]  # the head reads s / state_scale
    if config.algo == "ddqn":
        p["Dense_0"]["kernel"][THETA_DOT, :2] = [SLOPE * scale, -SLOPE * scale]
        p["Dense_1"]["kernel"][[0, 1], [0, 1]] = 1.0
        p["Dense_2"]["kernel"][[0, 1], [1, 0]] = 1.0  # unit 0 (theta_dot > 0) -> Q(push right)
    else:
        p["Dense_0"]["kernel"][THETA_DOT, 0] = 20.0 * scale
        p["Dense_1"]["kernel"][0, 0] = 1.0
        p["Dense_2"]["kernel"][0, 0] = 1.0
    params = jax.tree.map(jnp.asarray, {"params": p})
    return Policy(config, config.make_env(pixels=False), agent, 0, params, hparams, jnp.int32(config.total_steps),
                  config.num_evals)


def _visited(policy: Policy, explainer, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The head inputs the agent visits on its explanation's episodes: f64[N, m], and their actions [N, ...]."""
    key = jax.random.fold_in(jax.random.key(seed), policy.agent["seed"])
    data = jax.device_get(explainer.collect(policy.params, policy.hparams, policy.env_steps, key))
    alive = np.asarray(data["alive"]) > 0
    return np.asarray(data["x"], np.float64)[alive], np.asarray(data["action"])[alive]


def test_sensitivity_is_the_mean_slope_times_the_spread():
    """score = 3 x0 - x1^2 (x2 unread) on random rows, some masked out: by hand, 3 std(x0), mean |2 x1| std(x1), 0."""
    x = np.random.default_rng(0).normal(size=(200, 3)).astype(np.float32) * [1.0, 2.0, 5.0]
    mask = (np.arange(200) % 3 > 0).astype(np.float32)
    out = jax.jit(lambda x, m: sensitivity(lambda xb: 3 * xb[:, 0] - xb[:, 1] ** 2, x, m))(x, mask)
    kept = x[mask > 0].astype(np.float64)
    expected = [3 * kept[:, 0].std(), np.abs(2 * kept[:, 1]).mean() * kept[:, 1].std(), 0.0]
    np.testing.assert_allclose(out["sensitivity"], expected, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("discrete", [True, False])
def test_a_tree_as_arrays_predicts_as_scikit_learn(discrete):
    """On fresh points and on points exactly at its thresholds, where float32 rounding would send them the
    wrong way, and padded beside a deeper tree under vmap."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 3)).astype(np.float32)
    y = (x[:, 0] > 0.3).astype(int) + (x[:, 2] > -0.5) if discrete else np.stack([x[:, 0] * x[:, 1], x[:, 2]], 1)
    shallow, deep = (fit_tree(x, y, d, discrete) for d in (2, 5))
    test = rng.normal(size=(300, 3)).astype(np.float32)
    t = deep.tree_
    at = np.tile(test[:1], (t.node_count, 1))
    at[np.arange(t.node_count), np.maximum(t.feature, 0)] = t.threshold.astype(np.float32)  # on the split itself
    points = np.concatenate([test, at])
    trees = stack_trees([tree_arrays(m, np.arange(3), tree_nodes(5)) for m in (shallow, deep)])
    got = jax.jit(jax.vmap(lambda tree: predict(tree, jnp.asarray(points), 5)))(jax.tree.map(jnp.asarray, trees))
    for model, values in zip((shallow, deep), np.asarray(got)):
        np.testing.assert_allclose(values.reshape(len(points), -1), model.predict(points).reshape(len(points), -1),
                                   rtol=1e-6)


def test_rules_name_the_tree_s_tests_with_their_units():
    """A tree that splits on b, then twice on a: each leaf's path, the two tests on a merged into one range."""
    leaf = -1
    feature, threshold = [1, 0, leaf, leaf, 0, leaf, leaf], [0.5, -1.0, 0, 0, 2.0, 0, 0]
    left, right = [1, 3, 2, 3, 5, 5, 6], [2, 4, 2, 3, 6, 5, 6]  # a leaf points to itself
    tree = Tree(np.maximum(feature, 0), np.array(threshold, np.float32), np.array(left), np.array(right),
                value=np.array([0, 0, 1, 0, 0, 1, 0]), samples=np.array([14, 10, 4, 6, 4, 3, 1]),
                purity=np.array([1, 1, 1, 0.75, 1, 1, 1], np.float32))
    rules = tree_rules(tree, ["a", "b"], ["m", ""], lambda v: ["left", "right"][int(v)])
    assert rules == ["if b <= 0.5 and a <= -1 m: left [6 steps, 75%]", "if b <= 0.5 and -1 < a <= 2 m: right [3 steps]",
                     "if b <= 0.5 and a > 2 m: left [1 step]", "if b > 0.5: right [4 steps]"]


def _tests(node: dict) -> set[str]:
    """The inputs a tree.json tree tests."""
    return set() if "if" not in node else {node["if"]["input"]} | _tests(node["then"]) | _tests(node["else"])


def test_a_ddqn_policy_whose_rule_is_known_is_read_mapped_and_distilled(tmp_path):
    """Push right exactly where theta_dot > 0: the sensitivity ranks theta_dot first, at SLOPE x its spread,
    the others 0; the map's boundary is theta_dot = 0 across the plane; the tree is that one test, and it
    returns what the agent returns."""
    policy = _hand_made("cartpole")
    explainer = explanation.Explainer(policy.config, 8, explanation.DEPTH_SCAN)
    row = explanation.explain_policy(policy, explainer, 3, ("theta", "theta_dot"), 0, tmp_path)
    x, actions = _visited(policy, explainer, 0)
    np.testing.assert_array_equal(actions, x[:, THETA_DOT] > 0)  # the agent acts by the rule
    assert row["read_most"][0] == "theta_dot" and row["head_matches"] == 1.0
    assert row["sensitivity"]["theta_dot"] == pytest.approx(SLOPE * x[:, THETA_DOT].std(), rel=1e-4)
    assert [row["sensitivity"][n] for n in ("x", "x_dot", "theta")] == [0, 0, 0]
    (entry,) = row["maps"]
    assert entry["dims"] == ["theta", "theta_dot"]
    with np.load(entry["data"]) as m:
        assert m["u"].min() < x[:, 2].min() and m["v"].max() > x[:, THETA_DOT].max()  # the visited range, widened
        right = np.broadcast_to(m["v"][:, None] > 0, m["action"].shape)  # rows along theta_dot
        np.testing.assert_array_equal(m["action"], right)
        np.testing.assert_allclose(m["score"], SLOPE * np.abs(np.broadcast_to(m["v"][:, None], right.shape)),
                                   rtol=1e-5, atol=1e-6)
    assert Image.open(entry["file"]).size[0] > 300 and (tmp_path / "agent-000" / "sensitivity.png").is_file()
    tree = row["tree"]
    assert tree["fitted_depth"] == 1 and tree["fidelity"] == 1.0 and tree["fidelity_kind"] == "agreement"
    low, high = (r.split(" rad/s: ") for r in tree["rules"])
    assert low[0].startswith("if theta_dot <= ") and low[1].startswith("push left")
    assert high[0].startswith("if theta_dot > ") and high[1].startswith("push right")
    threshold = float(low[0].split("<= ")[1])
    assert abs(threshold) < 0.02 * x[:, THETA_DOT].std()  # at the rule's 0, to the visited states' resolution
    saved = json.loads((tmp_path / "agent-000" / "tree.json").read_text())["tree"]
    assert saved["if"]["input"] == "theta_dot" and saved["if"]["threshold"] == pytest.approx(threshold, rel=1e-3)
    assert tree["return"] == pytest.approx(row["return"]) and row["return"] > 100  # the rule balances a while
    assert row["smallest_depth_within"] == 1 and len(row["depth_scan"]) == 8


def test_dagger_labels_the_states_a_tree_meets_with_the_agents_actions_and_margins(tmp_path):
    """A tree that always pushes left meets other states than the agent; each joins its data labelled by the
    rule (theta_dot > 0), weighted by the hand-made Q margin SLOPE * |theta_dot|. Two rounds still recover
    the rule, at the agent's return."""
    policy = _hand_made("cartpole")
    explainer = explanation.Explainer(policy.config, 8, explanation.DEPTH_SCAN)
    x, y = _visited(policy, explainer, 0)
    x = x.astype(np.float32)
    left = fit_tree(x, np.zeros(len(x), int), 1, True)  # one leaf: push left
    trees = stack_trees([tree_arrays(m, np.arange(4), tree_nodes(2)) for m in (left, fit_tree(x, y, 1, True))])
    data = [(x, y, np.ones(len(x)))] * 2
    grown = explanation.dagger_data(policy, explainer, data, trees, jax.random.key(5), True)
    for (xd, yd, wd), kept in zip(grown, data):
        new_x, new_y, new_w = (v[len(kept[0]):] for v in (xd, yd, wd))
        assert len(new_x) > 0
        np.testing.assert_array_equal(new_y, new_x[:, THETA_DOT] > 0)
        np.testing.assert_allclose(new_w, SLOPE * np.abs(new_x[:, THETA_DOT]), rtol=1e-4, atol=1e-6)
    assert len(grown[0][0]) - len(x) < len(grown[1][0]) - len(x)  # pushing left, the pole falls sooner
    row = explanation.explain_policy(policy, explainer, 3, None, 0, tmp_path, dagger=2)
    assert row["tree"]["rules"][0].startswith("if theta_dot <= ") and row["tree"]["dagger"] == 2
    assert row["tree"]["return"] == pytest.approx(row["return"])


def test_a_ppo_policy_whose_rule_is_known_is_read_mapped_and_distilled(tmp_path):
    """A force of theta_dot's sign: the map's mean force changes sign at theta_dot = 0, the regression tree
    splits on theta_dot alone and tracks the force (R^2), and its return is the agent's within 10%."""
    policy = _hand_made("cartpole-continuous")
    explainer = explanation.Explainer(policy.config, 8, explanation.DEPTH_SCAN)
    row = explanation.explain_policy(policy, explainer, 3, None, 0, tmp_path)
    assert row["read_most"][0] == "theta_dot" and row["head_matches"] == 1.0
    assert [row["sensitivity"][n] for n in ("x", "x_dot", "theta")] == [0, 0, 0]
    for entry in row["maps"]:
        assert entry["dims"][0] == "theta_dot"  # the default planes start from the most read dimension
        with np.load(entry["data"]) as m:
            force = m["action"][..., 0]
            np.testing.assert_array_equal(np.sign(force), np.sign(np.broadcast_to(m["u"][None, :], force.shape)))
            assert np.abs(force).max() <= 1.0  # the force the env gets, clipped to its bounds
    tree = row["tree"]
    assert tree["fidelity_kind"] == "R^2" and tree["fidelity"] > 0.95
    assert all(r.startswith("if ") and " rad/s: force " in r for r in tree["rules"]) and len(tree["rules"]) == 8
    assert _tests(json.loads((tmp_path / "agent-000" / "tree.json").read_text())["tree"]) == {"theta_dot"}
    assert row["tree"]["return"] >= 0.9 * row["return"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny trained PSRL run: agent 0 is E2E-(0+n) (beta 0), agent 1 PSRL-0."""
    out = tmp_path_factory.mktemp("explain") / "run"
    assert train.main(["--env", "cartpole", "--beta", "0,1", "--no-progress", "--out", str(out),
                       *sets({**TINY_DDQN, "k_max": 2})]) == 0
    return out


def test_psrl_explain_writes_its_files(run, capsys):
    assert explain.main([str(run), "--agent", "1", "--episodes", "32"]) == 0
    printed = capsys.readouterr().out
    result = json.loads((run / "explain" / "explain.json").read_text())
    (row,) = result["agents"]
    assert row["reads"] == "g(o)" and row["inputs"] == ["x", "x_dot", "theta", "theta_dot", "h1", "h2"]
    assert list(row["sensitivity"]) == ["x", "x_dot", "theta", "theta_dot"]  # K = 0: no latent is read
    assert row["head_matches"] == 1.0  # the head, run on what it read, takes the agent's actions
    assert row["episodes"] == 32 and len(row["depth_scan"]) == 8 and len(row["maps"]) == 2
    assert 0 <= row["tree"]["fidelity"] <= 1 and np.isfinite(row["state_mse"])
    folder = run / "explain" / "agent-001"
    for name in ("sensitivity.png", "rules.txt", "tree.json", *(f"policy-map-{'-'.join(m['dims'])}.png"
                                                                 for m in row["maps"])):
        assert (folder / name).stat().st_size > 100, name
    assert f"agent 1 (seed=0, K=0, beta=1): return {row['return']:.4g}, MSE of g {row['state_mse']:.4g}" in printed
    page = (run / "explain" / "explain.md").read_text()
    assert page.startswith("# What the policy does: cartpole / psrl") and "## Agent 1 (seed=0, K=0, beta=1)" in page
    assert "](agent-001/policy-map-" in page


def test_trees_act_on_g_of_the_pixels_as_they_do_stepped_by_hand(run):
    """Trees splitting PSRL-0's g(o) at the median of a dimension (push left below, right above), run by the
    jitted rollout, return what stepping the env here does with load_policy's g(o) and the same test."""
    policy = psrl_jax.load_policy(run, agent=1)
    explainer = explanation.explainer_for(policy.config, 32, explanation.DEPTH_SCAN)  # the CLI's, traced already
    x, _ = _visited(policy, explainer, 0)
    values = [np.unique(x[:, d].astype(np.float32)) for d in range(4)]
    medians = np.array([(v[len(v) // 2] + v[len(v) // 2 - 1]) / 2 for v in values], np.float32)  # between two visited

    def one_test(dim):
        nodes = tree_nodes(explanation.DEPTH_SCAN)
        own = np.arange(nodes)
        return Tree(np.full(nodes, dim, np.int32), np.full(nodes, medians[dim], np.float32),
                    np.where(own == 0, 1, own).astype(np.int32), np.where(own == 0, 2, own).astype(np.int32),
                    np.where(own == 2, 1, 0).astype(np.int32), np.zeros(nodes, np.int32), np.ones(nodes, np.float32))

    dims = [0, 1, 2, 3, 0, 1, 2, 3]
    key = jax.random.fold_in(jax.random.key(0), policy.agent["seed"])
    returns = np.asarray(explainer.trees(policy.params, policy.hparams, policy.env_steps,
                                         jax.tree.map(jnp.asarray, stack_trees([one_test(d) for d in dims])), key))
    env, n = policy.env, 32
    step = jax.jit(jax.vmap(env.step))
    for dim in (2, 3):  # theta and theta_dot
        k, k_reset = jax.random.split(key)  # as evaluate.make_rollout draws the episodes
        obs, state = jax.vmap(env.reset)(jax.random.split(k_reset, n))
        alive, ret = np.ones(n), np.zeros(n)
        while alive.any():
            k, k_env = jax.random.split(k)
            g = np.asarray(policy.predict_state(obs))
            action = jnp.asarray((g[:, dim] > medians[dim]).astype(np.int32))
            obs, state, reward, terminated, truncated, _ = step(jax.random.split(k_env, n), state, action)
            ret += alive * np.asarray(reward)
            alive *= 1.0 - np.asarray(terminated | truncated)
        np.testing.assert_allclose(returns[dim], ret, err_msg=f"the tree on g dimension {dim}")


def test_the_reproduction_explains_the_psrl_cell_and_reports_its_trees(run, tmp_path):
    results = ResultsFolder(tmp_path / "results")
    shutil.copytree(run, results.cell("cartpole", "psrl").path, ignore=shutil.ignore_patterns("explain"))
    reproduction.explain_env(results, "cartpole")
    rows = explanation.read_explanation(results.cell("cartpole", "psrl").path)["agents"]
    assert [(r["k"], r["beta"]) for r in rows] == [(0, 0.0), (0, 1.0)] and rows[0]["episodes"] == 32
    assert {r["tree"]["dagger"] for r in rows} == {experiment.EXPLAIN_DAGGER}
    assert [r["reads"] for r in rows] == ["an unsupervised bottleneck", "g(o)"]
    assert rows[0]["inputs"][:4] == ["z1", "z2", "z3", "z4"] and rows[0]["head_matches"] == 1.0  # no names
    (table,) = distilled_table({"cartpole": read_env(results, "cartpole")})
    for prefix, row in (("e2e", rows[0]), ("psrl0", rows[1])):
        assert table[f"{prefix}_seeds"] == 1 and table[f"{prefix}_tree_return_mean"] == row["tree"]["return"]
        assert table[f"{prefix}_fidelity_mean"] == row["tree"]["fidelity"] and table[f"{prefix}_return_std"] == 0
        assert table[f"{prefix}_within_depth"] == row["smallest_depth_within"]  # one seed: its own
    section = distilled_section({"cartpole": read_env(results, "cartpole")})
    assert section.splitlines()[-1].startswith(f"| CartPole | 1 | {rows[1]['return']:.4g} +- 0 | ")
    assert f"The trees are refitted over {experiment.EXPLAIN_DAGGER} rounds of DAgger" in section  # as recorded
    once = read_env(results, "cartpole")
    for row in once["explain"]:
        row["tree"]["dagger"] = 0  # as a run without DAgger records it
    assert "DAgger" not in distilled_section({"cartpole": once})


def test_bad_input_gets_one_line_that_names_the_problem(run, tmp_path, capsys):
    stopped = tmp_path / "stopped"
    shutil.copytree(run, stopped, ignore=shutil.ignore_patterns("checkpoint", "explain"))
    cases = [([str(tmp_path)], "holds no run"),
             ([str(stopped)], "has no checkpoint yet to read the parameters from"),
             ([str(run), "--agent", "0", "2"], "no agent 2 in"),
             ([str(run), "--dims", "theta,omega"], "--dims: unknown dimension 'omega' of cartpole; valid: x, x_dot, "
                                                   "theta, theta_dot"),
             ([str(run), "--dims", "theta"], "--dims takes two different dimensions of the state, as a,b"),
             ([str(run), "--depth", "0"], "--depth must be >= 1; got 0"),
             ([str(run), "--dagger", "-1"], "--dagger must be >= 0"),
             ([str(run), "--episodes", "1"], "--episodes must be >= 2")]
    for args, message in cases:
        assert explain.main(args) == 2, args
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1, err
    with pytest.raises(ConfigError, match="--dims: e2e agents read the CNN's features, not g"):
        explanation.parse_dims("theta,theta_dot", make_config("cartpole", overrides={"method": "e2e"}))
