"""Frames as pictures: an episode's frames, a labelled contact sheet of them, an animated GIF."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from PIL import Image, ImageDraw

LABEL_PX = 12
GAP = 2


def episode_frames(env, seed: int, max_steps: int) -> np.ndarray:
    """Newest frame at reset and after each step of one random episode -> uint8[T, H, W]."""
    key = jax.random.key(seed)
    key, k = jax.random.split(key)
    obs, state = jax.jit(env.reset)(k)
    step = jax.jit(env.step)
    space = env.action_space(env.default_params)
    frames = [np.asarray(obs[-1])]
    for _ in range(max_steps):
        key, k_act, k_step = jax.random.split(key, 3)
        obs, state, _, terminated, truncated, _ = step(k_step, state, space.sample(k_act))
        if terminated or truncated:  # obs is already the next episode's first frame
            break
        frames.append(np.asarray(obs[-1]))
    return np.stack(frames)


def contact_sheet(tiles: np.ndarray, labels: list[str], scale: int, cols: int) -> Image.Image:
    """uint8[N, H, W] tiles -> one grey image, `cols` tiles a row, each labelled below."""
    n, h, w = tiles.shape
    cols = min(cols, n)
    rows = -(-n // cols)
    th, tw = h * scale, w * scale
    sheet = Image.new("L", (cols * (tw + GAP) + GAP, rows * (th + LABEL_PX + GAP) + GAP), 96)
    draw = ImageDraw.Draw(sheet)
    for i, (tile, label) in enumerate(zip(tiles, labels)):
        x = GAP + (i % cols) * (tw + GAP)
        y = GAP + (i // cols) * (th + LABEL_PX + GAP)
        sheet.paste(Image.fromarray(tile).resize((tw, th), Image.NEAREST), (x, y))
        draw.text((x + 2, y + th), label, fill=255)
    return sheet


def write_gif(frames: np.ndarray, labels: list[str], path: Path, scale: int, ms: int = 50) -> None:
    """uint8[T, H, W] frames -> an animated GIF at `ms` per frame, each frame a one-tile contact sheet."""
    big = [contact_sheet(f[None], [label], scale, 1) for f, label in zip(frames, labels, strict=True)]
    big[0].save(path, save_all=True, append_images=big[1:], duration=ms, loop=0)
