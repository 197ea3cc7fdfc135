"""Figures of a run: learning curves from its metrics, and one episode's state trace."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
