"""A policy's decision over a plane of two of its inputs, the others held where the visited states are.

    hold = hold_point(x, mask, latent)                  # f64[m]: the median visited input (latents: mean)
    u, v, points = plane(x, mask, a, b, hold, size=101) # a grid over the visited range of inputs a and b
    decision = decide(points)                           # any batched decision: the greedy action, a margin
    draw_discrete_map(...), draw_continuous_map(...)    # the picture, with the visited states over it

The grid spans the visited range of each of the two inputs, widened by a tenth on each side;
points[i * size + j] has input a at u[j] and input b at v[i], so a decision reshaped to [size,
size] is an image with b up and a across.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Patch

from psrl_jax.plots import plt, save

MAP_SIZE = 101  # grid points per axis
VISITED_SHOWN = 4000  # visited states drawn over a map, at most (evenly spaced over the episodes)


def hold_point(x: np.ndarray, mask: np.ndarray, latent: np.ndarray) -> np.ndarray:
    """Where the inputs not on a map's axes are held: the median over the visited rows of x f[N, m]
    (mask f[N] > 0), the mean for the dimensions where latent bool[m] -> f64[m]."""
    seen = np.asarray(x, np.float64)[np.asarray(mask) > 0]
    return np.where(latent, seen.mean(0), np.median(seen, 0))


def plane(x: np.ndarray, mask: np.ndarray, a: int, b: int, hold: np.ndarray, size: int = MAP_SIZE,
          margin: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid of inputs over dimensions a and b -> (u f32[size] of a, v f32[size] of b, points
    f32[size * size, m]: hold, with a = u[j] and b = v[i] at row i * size + j)."""
    seen = np.asarray(x, np.float64)[np.asarray(mask) > 0]

    def axis(d):
        low, high = seen[:, d].min(), seen[:, d].max()
        pad = margin * (high - low) if high > low else max(abs(low), 1.0) * margin
        return np.linspace(low - pad, high + pad, size)

    u, v = axis(a), axis(b)
    points = np.tile(np.asarray(hold, np.float64), (size * size, 1))
    points[:, a] = np.tile(u, size)
    points[:, b] = np.repeat(v, size)
    return u.astype(np.float32), v.astype(np.float32), points.astype(np.float32)


def _visited(ax, xy: np.ndarray, name: str) -> None:
    step = max(1, len(xy) // VISITED_SHOWN)
    ax.scatter(xy[::step, 0], xy[::step, 1], s=2, c="black", alpha=0.35, linewidths=0, label=f"visited {name}")


def draw_discrete_map(u, v, action: np.ndarray, margin: np.ndarray, visited: np.ndarray, labels: tuple[str, str],
                      action_names: list[str], margin_name: str, visited_name: str, path: str | Path,
                      title: str) -> Path:
    """The greedy action as colour, paler where its margin over the next best action (margin_name)
    is small, over the plane; action, margin [size, size] (rows along v); visited f[N, 2] on top,
    labelled visited_name ("g(o)", "s")."""
    colours = np.asarray(plt.get_cmap("tab10").colors)[: len(action_names)]
    strength = np.clip(margin / max(float(np.max(margin)), 1e-12), 0.0, 1.0)[..., None]
    image = 1.0 - (0.25 + 0.75 * strength) * (1.0 - colours[action])  # towards white where the margin is small
    fig, ax = plt.subplots(figsize=(6.2, 5))
    ax.imshow(image, origin="lower", extent=(u[0], u[-1], v[0], v[-1]), aspect="auto", interpolation="nearest")
    _visited(ax, visited, visited_name)
    handles = [Patch(color=colours[i], label=name) for i, name in enumerate(action_names) if np.any(action == i)]
    ax.legend(handles=handles + [ax.collections[0]], fontsize=8, loc="upper right")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(f"{title}\ncolour: greedy action; pale where its {margin_name} is small", fontsize=9)
    return save(fig, path)


def draw_continuous_map(u, v, mean: np.ndarray, visited: np.ndarray, labels: tuple[str, str],
                        action_names: list[str], visited_name: str, path: str | Path, title: str) -> Path:
    """The mean action over the plane, one panel per action dimension; mean [size, size, A]."""
    count = mean.shape[-1]
    fig, axes = plt.subplots(1, count, figsize=(5.6 * count, 4.6), squeeze=False)
    for j, ax in enumerate(axes[0]):
        top = float(np.max(np.abs(mean[..., j]))) or 1.0
        shown = ax.imshow(mean[..., j], origin="lower", extent=(u[0], u[-1], v[0], v[-1]), aspect="auto",
                          cmap="coolwarm", vmin=-top, vmax=top, interpolation="nearest")
        fig.colorbar(shown, ax=ax, label=f"mean action: {action_names[j]}")
        _visited(ax, visited, visited_name)
        if j == 0:
            ax.legend(fontsize=8, loc="upper right")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
    fig.suptitle(title, fontsize=9)
    return save(fig, path)
