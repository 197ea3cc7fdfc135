"""A policy distilled into decision trees: fitted to its actions on some episodes, scored on others
by how often they act as it does, and run in the env as the policy, on the inputs the agent's
network computes from pixels.

    models, trees, scores = distil([(x_fit, a_fit, None)] * len(depths), x_test, a_test, columns, depths, discrete, nodes)
    run = jax.vmap(make_tree_rollout(config, episodes, steps), in_axes=(None, None, None, 0, None))
    returns = run(params, hparams, env_steps, trees, key)       # f32[len(depths), episodes]
    visit = jax.vmap(make_tree_visits(config, episodes, steps), in_axes=(None, None, None, 0, None))

With the key of the agent's own episodes, the trees start from the states the agent started from.
make_tree_visits records the inputs a tree meets when it acts, for DAgger (explanation.distil_policy):
the agent labels them, and the tree is fitted again on its own states too.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from sklearn.metrics import r2_score

from psrl_jax.config import Config
from psrl_jax.decision_tree import Tree, fit_tree, predict, stack_trees, tree_arrays
from psrl_jax.evaluate import make_rollout, make_trace
from psrl_jax.methods import METHODS
from psrl_jax.policy_head import make_reader


def tree_nodes(depth: int) -> int:
    """The most nodes a binary tree of `depth` has: the size every tree of a scan is padded to."""
    return 2 ** (depth + 1) - 1


def fidelity(model, x: np.ndarray, y: np.ndarray, discrete: bool) -> float:
    """How well the tree acts as the agent on x f[N, m]: the share of steps with the agent's action y
    int[N] (discrete), or R^2 of y f[N, A], averaged over action dimensions (continuous)."""
    guess = model.predict(x)
    if discrete:
        return float(np.mean(guess == y))
    return float(r2_score(y, guess.reshape(y.shape), multioutput="uniform_average"))


def distil(data: list[tuple], x_test, y_test, columns: np.ndarray, depths: list[int], discrete: bool,
           nodes: int) -> tuple[list, Tree, list[float]]:
    """A tree per depth in `depths`, each fitted on its own data (x f[N, m], y, weight f[N] or None) on
    x[:, columns], scored on the test rows -> (the models, their Trees over all m inputs stacked on a [D]
    axis and padded to `nodes`, their fidelities)."""
    columns = np.asarray(columns)
    models = [fit_tree(x[:, columns], y, d, discrete, weight=w) for (x, y, w), d in zip(data, depths)]
    scores = [fidelity(m, x_test[:, columns], y_test, discrete) for m in models]
    return models, stack_trees([tree_arrays(m, columns, nodes) for m in models]), scores


def _tree_policy(config: Config, steps: int):
    """-> (the env, policy(params, hparams, env_steps, tree) -> act(obs, s) -> (action, x)): the tree acting
    on the head's input x that the agent's network reads from each observation (policy_head.make_reader:
    g(o) from pixels for PSRL); steps (static) at least the tree's depth. Continuous actions are clipped
    to the action space."""
    env = config.make_env(METHODS[config.method].pixels)
    space = env.action_space()
    discrete = hasattr(space, "n")
    read = make_reader(config)

    def policy(params, hparams, env_steps, tree: Tree):
        def act(obs, s):
            x = read(params, hparams, env_steps, obs, s)
            value = predict(tree, x, steps)
            return (value if discrete else jnp.clip(value, space.low, space.high)), x

        return act

    return env, policy


def make_tree_rollout(config: Config, episodes: int, steps: int):
    """Build run(params, hparams, env_steps, tree: Tree, key) -> f32[episodes]: the returns of
    `episodes` fresh episodes with the tree as the policy (_tree_policy)."""
    env, policy = _tree_policy(config, steps)
    rollout = make_rollout(env, episodes)

    def record(total, t, step):
        return total + step.alive * step.reward

    def run(params, hparams, env_steps, tree: Tree, key):
        return rollout(policy(params, hparams, env_steps, tree), key, jnp.zeros(episodes), record)

    return run


def make_tree_visits(config: Config, episodes: int, steps: int):
    """Build visit(params, hparams, env_steps, tree: Tree, key) -> {"x": f32[T, E, m], "alive": f32[T, E]}:
    the head's inputs at every step of `episodes` fresh episodes with the tree as the policy."""
    env, policy = _tree_policy(config, steps)
    trace = make_trace(env, episodes, lambda step: {"x": step.pred, "alive": step.alive})

    def visit(params, hparams, env_steps, tree: Tree, key):
        return trace(policy(params, hparams, env_steps, tree), key)

    return visit
