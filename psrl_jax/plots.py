"""Learning-curve figures from a run's metrics."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
