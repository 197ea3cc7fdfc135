"""Figures of a run: learning curves from its metrics, one episode's state trace, and a sweep's
return over its grid."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from psrl_jax.agents import point_label  # noqa: E402

SWEEP_BARS = 25  # grid points shown in a sweep's ranked bar chart


def save(fig, path: str | Path) -> Path:
    """Lay out `fig`, write it to `path` as every figure of psrl-jax is written, and close it."""
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def learning_curves(groups: dict[str, dict], path: str | Path, title: str) -> Path:
    """One line per group (mean over seeds) with a band of +- one std, against env steps.

    groups: label -> {"env_steps": [E], "return": [S, E], "state_mse": [S, E]}.
    Draws the return, and the state predictor's test MSE where the method has one.
    """
    has_mse = any(np.isfinite(g["state_mse"]).any() for g in groups.values())
    fig, axes = plt.subplots(1, 2 if has_mse else 1, figsize=(11 if has_mse else 6, 4), squeeze=False)
    panels = [("return", "mean episodic return", False), ("state_mse", "test MSE of g(o), raw units", True)]
    for ax, (key, label, log) in zip(axes[0], panels):
        for name, g in groups.items():
            y = np.asarray(g[key], float)
            if not np.isfinite(y).any():
                continue
            mean, std = np.nanmean(y, 0), np.nanstd(y, 0)
            ax.plot(g["env_steps"], mean, label=name)
            ax.fill_between(g["env_steps"], mean - std, mean + std, alpha=0.25)
        ax.set_xlabel("env steps per agent")
        ax.set_ylabel(label)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    return save(fig, path)


def state_trace(s: np.ndarray, g: np.ndarray | None, names: tuple[str, ...], path: str | Path, title: str) -> Path:
    """One panel per dimension of the true state s f[T, n] against the step, with the state
    predictor's g f[T, n] (raw units) over it, or s alone where g is None."""
    n = s.shape[1]
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows + 0.6), squeeze=False, sharex=True)
    for j, ax in enumerate(axes.flat):
        if j >= n:
            ax.set_visible(False)
            continue
        ax.plot(s[:, j], color="black", lw=1.2, label="true state s")
        if g is not None:
            ax.plot(g[:, j], color="tab:orange", lw=1.2, ls="--", label="g(o)")
        ax.set_title(names[j], fontsize=9)
        ax.grid(alpha=0.3)
        if j + cols >= n:  # no panel below
            ax.set_xlabel("step")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save(fig, path)


def sweep_figure(grid: dict, ranking: list[dict], path: str | Path, title: str) -> Path:
    """Mean final return over the grid: a heatmap when two keys vary (cells labelled), mean
    +- std over seeds (and AUC) against the value when one does, else ranked bars of the
    best SWEEP_BARS points."""
    varying = [n for n, v in grid.items() if len(v) > 1]

    def point(**values):  # keys with one value are the same at every point
        return next(p for p in ranking if all(p[n] == v for n, v in values.items()))

    if len(varying) == 2:
        a, b = varying
        z = np.array([[point(**{a: u, b: v})["return_mean"] for v in grid[b]] for u in grid[a]])
        fig, ax = plt.subplots(figsize=(2.5 + 1.1 * len(grid[b]), 1.8 + 0.7 * len(grid[a])))
        image = ax.imshow(z, cmap="viridis", aspect="auto", origin="lower")
        middle = (z.min() + z.max()) / 2
        for (i, j), value in np.ndenumerate(z):
            ax.text(j, i, f"{value:.1f}", ha="center", va="center", color="k" if value > middle else "w", fontsize=8)
        ax.set_xticks(range(len(grid[b])), [f"{v:g}" for v in grid[b]])
        ax.set_yticks(range(len(grid[a])), [f"{v:g}" for v in grid[a]])
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        fig.colorbar(image, ax=ax, label="mean final return")
    elif len(varying) == 1:
        (key,) = varying
        points = [point(**{key: v}) for v in grid[key]]
        x = np.arange(len(points))  # evenly spaced, labelled with the values (which may be 0 or span decades)
        fig, ax = plt.subplots(figsize=(6, 4))
        for stat, label in (("return", "final return"), ("auc", "AUC (mean evaluation return)")):
            mean, std = np.array([p[f"{stat}_mean"] for p in points]), np.array([p[f"{stat}_std"] for p in points])
            ax.plot(x, mean, marker="o", label=label)
            ax.fill_between(x, mean - std, mean + std, alpha=0.25)
        ax.set_xticks(x, [f"{v:g}" for v in grid[key]])
        ax.set_xlabel(key)
        ax.set_ylabel("return, mean +- std over seeds")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    else:
        top = ranking[:SWEEP_BARS]
        fig, ax = plt.subplots(figsize=(7, 1.5 + 0.3 * len(top)))
        y = np.arange(len(top))
        ax.barh(y, [p["return_mean"] for p in top], xerr=[p["return_std"] for p in top], alpha=0.8)
        ax.set_yticks(y, [point_label({n: p[n] for n in grid}) for p in top], fontsize=8)
        ax.invert_yaxis()  # best on top
        ax.set_xlabel("final return, mean +- std over seeds")
        ax.grid(alpha=0.3, axis="x")
        if len(ranking) > SWEEP_BARS:
            title += f" (best {SWEEP_BARS} of {len(ranking)} points)"
    ax.set_title(title, fontsize=10)
    return save(fig, path)
