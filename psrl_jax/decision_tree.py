"""A decision tree of bounded depth (scikit-learn's CART), as arrays that jnp evaluates inside jit, and as rules.

    model = fit_tree(x, actions, depth=3, discrete=True)         # on the host
    tree = tree_arrays(model, columns, nodes=15)                 # Tree of arrays, padded to 15 nodes
    predict(tree, x_batch, steps=3)                              # jittable: the leaves' values
    print(tree_rules(tree, names, describe_value))               # "if theta_dot > 0.31: push right"

Node i sends x left where x[feature[i]] <= threshold[i], else right. A leaf points to itself on
both sides, so `steps` (at least the tree's depth) rounds of one gather each reach every leaf,
and trees of several depths padded to one size run side by side under vmap.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor


class Tree(NamedTuple):
    """A binary tree of N nodes, node 0 its root."""

    feature: np.ndarray  # i32[N]: the input dimension node i splits on (0 at leaves)
    threshold: np.ndarray  # f32[N]: x[feature] <= threshold goes left
    left: np.ndarray  # i32[N]: the left child (a leaf: itself)
    right: np.ndarray  # i32[N]: the right child (a leaf: itself)
    value: np.ndarray  # i32[N] (the class, discrete) or f32[N, A] (the mean, continuous): what a leaf gives
    samples: np.ndarray  # i32[N]: the fitting rows that reach node i
    purity: np.ndarray  # f32[N]: the share of those rows whose class is the leaf's (1 for a regression)


def fit_tree(x: np.ndarray, y: np.ndarray, depth: int, discrete: bool, seed: int = 0, weight: np.ndarray | None = None):
    """A CART tree of depth at most `depth` from x f[N, m] to y: int[N] classes (discrete) or
    f[N, A] targets (a regression on every column at once); weight f[N]: each row's (default 1)."""
    chex.assert_rank(x, 2)
    cls = DecisionTreeClassifier if discrete else DecisionTreeRegressor
    return cls(max_depth=depth, random_state=seed).fit(x, y, sample_weight=weight)


def _floor32(t: np.ndarray) -> np.ndarray:
    """The largest float32 at most each threshold: float32 x <= t exactly where x <= floor32(t)."""
    t32 = t.astype(np.float32)
    return np.where(t32.astype(np.float64) > t, np.nextafter(t32, np.float32(-np.inf)), t32)


def tree_arrays(model, columns: np.ndarray, nodes: int | None = None) -> Tree:
    """The fitted `model` as a Tree over the inputs it will be given: its features are indices into
    `columns` (the model's input i is column columns[i]); padded with unreachable leaves to `nodes`."""
    t = model.tree_
    count = t.node_count
    nodes = count if nodes is None else nodes
    if nodes < count:
        raise ValueError(f"a tree of {count} nodes does not fit in {nodes}")
    leaf = t.children_left < 0
    own = np.arange(count)
    counts = t.value[:, 0, :] * t.weighted_n_node_samples[:, None] if hasattr(model, "classes_") else None
    if counts is not None:
        best = np.argmax(counts, 1)
        value = np.asarray(model.classes_)[best].astype(np.int32)
        purity = (counts[own, best] / np.maximum(counts.sum(1), 1e-12)).astype(np.float32)
    else:
        value, purity = t.value[:, :, 0].astype(np.float32), np.ones(count, np.float32)
    pad = nodes - count
    extra = np.arange(count, nodes)

    def padded(a, fill):
        return np.concatenate([a, np.full((pad, *a.shape[1:]), fill, a.dtype)])

    return Tree(feature=padded(np.where(leaf, 0, np.asarray(columns)[np.maximum(t.feature, 0)]).astype(np.int32), 0),
                threshold=padded(np.where(leaf, 0.0, _floor32(t.threshold)).astype(np.float32), 0),
                left=np.concatenate([np.where(leaf, own, t.children_left), extra]).astype(np.int32),
                right=np.concatenate([np.where(leaf, own, t.children_right), extra]).astype(np.int32),
                value=padded(value, 0), samples=padded(t.n_node_samples.astype(np.int32), 0),
                purity=padded(purity, 0))


def stack_trees(trees: list[Tree]) -> Tree:
    """Trees of one size stacked on a leading [D] axis, for vmap."""
    return Tree(*(np.stack(parts) for parts in zip(*trees)))


def predict(tree: Tree, x: jax.Array, steps: int) -> jax.Array:
    """The leaf values the tree gives x f32[B, m] -> i32[B] or f32[B, A]; steps (static) >= its depth."""
    chex.assert_rank(x, 2)

    def down(_, node):
        xi = jnp.take_along_axis(x, tree.feature[node][:, None], axis=1)[:, 0]
        return jnp.where(xi <= tree.threshold[node], tree.left[node], tree.right[node])

    leaf = jax.lax.fori_loop(0, steps, down, jnp.zeros(x.shape[0], jnp.int32))
    return jnp.asarray(tree.value)[leaf]


def is_leaf(tree: Tree, i: int) -> bool:
    return tree.left[i] == i


def leaves(tree: Tree) -> list[tuple[int, list[tuple[int, bool, float]]]]:
    """Every leaf with the path to it: [(leaf, [(feature, goes right, threshold), ...])], left first."""
    found, todo = [], [(0, [])]
    while todo:
        i, path = todo.pop()
        if is_leaf(tree, i):
            found.append((i, path))
            continue
        f, t = int(tree.feature[i]), float(tree.threshold[i])
        todo += [(int(tree.right[i]), path + [(f, True, t)]), (int(tree.left[i]), path + [(f, False, t)])]
    return found


def _conditions(path, names, units) -> str:
    """A path's tests as the tightest bound per input: 'a <= 1 and -0.5 < b <= 2'."""
    bounds: dict[int, list] = {}
    for f, right, t in path:
        low, high = bounds.setdefault(f, [-np.inf, np.inf])
        bounds[f] = [max(low, t), high] if right else [low, min(high, t)]
    parts = []
    for f, (low, high) in bounds.items():
        unit = f" {units[f]}" if units[f] else ""
        if np.isfinite(low) and np.isfinite(high):
            parts.append(f"{low:.4g} < {names[f]} <= {high:.4g}{unit}")
        elif np.isfinite(low):
            parts.append(f"{names[f]} > {low:.4g}{unit}")
        else:
            parts.append(f"{names[f]} <= {high:.4g}{unit}")
    return " and ".join(parts)


def tree_rules(tree: Tree, names, units, describe: Callable) -> list[str]:
    """One line per leaf: 'if theta_dot > 0.31 rad/s and theta > -0.02 rad: push right [812 steps, 99%]'.
    names, units: per input dimension ('' for none); describe(value) -> the leaf's action in words."""
    lines = []
    for leaf, path in leaves(tree):
        share = f", {100 * float(tree.purity[leaf]):.0f}%" if float(tree.purity[leaf]) < 1 else ""
        steps = int(tree.samples[leaf])
        what = f"{describe(tree.value[leaf])} [{steps} step{'' if steps == 1 else 's'}{share}]"
        lines.append(f"if {_conditions(path, names, units)}: {what}" if path else f"always: {what}")
    return lines


def tree_json(tree: Tree, names, describe: Callable) -> dict:
    """The tree as nested nodes: {"if": {"input", "index", "threshold"}, "then" (<=), "else" (>)} and
    leaves {"action", "value", "samples", "purity"}."""
    def node(i):
        if is_leaf(tree, i):
            value = tree.value[i]
            return {"action": describe(value), "value": np.asarray(value).tolist(), "samples": int(tree.samples[i]),
                    "purity": float(tree.purity[i])}
        f = int(tree.feature[i])
        return {"if": {"input": names[f], "index": f, "threshold": float(tree.threshold[i])},
                "then": node(int(tree.left[i])), "else": node(int(tree.right[i]))}

    return node(0)
