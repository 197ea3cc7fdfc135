"""Look at what the agent sees: a contact sheet (and optionally a GIF) of an episode's frames.

    python -m psrl_jax.envs.show --env cartpole --out cartpole.png          # contact sheet, PNG
    python -m psrl_jax.envs.show --env pendulum --out pendulum.png --gif    # and pendulum.gif
    python -m psrl_jax.envs.show --env all --out envs.png                   # one frame of each env
    python -m psrl_jax.envs.show --env cartpole --out marked.png --last-action   # frames that show the last action

Actions are uniformly random. Each tile is the newest frame of the observation's stack,
enlarged with nearest-neighbour sampling so the pixels stay visible, with its step number.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import make, names as registered
from .pictures import contact_sheet, episode_frames, write_gif


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m psrl_jax.envs.show", description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True, help=f"one of {', '.join(registered())}, or all")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--gif", nargs="?", const="", default=None, help="also write a GIF (default: OUT with .gif)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=200, help="longest episode shown")
    p.add_argument("--max-tiles", type=int, default=32, help="frames on the sheet, evenly spaced")
    p.add_argument("--cols", type=int, default=8)
    p.add_argument("--scale", type=int, default=3, help="pixel enlargement")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--last-action", action="store_true", help="each frame shows the action that led to it")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    names = registered() if a.env == "all" else [a.env]
    try:
        built = [make(n, image_size=a.image_size, frame_stack=1, last_action=a.last_action) for n in names]
    except ValueError as e:
        p.error(str(e))

    if a.env == "all":  # one frame, a few steps into a random episode, of each env
        tiles = np.stack([episode_frames(env, a.seed, 8)[-1] for env in built])
        contact_sheet(tiles, names, a.scale, len(names)).save(out)
        print(f"wrote {out}")
        return 0

    frames = episode_frames(built[0], a.seed, a.steps)
    idx = np.unique(np.linspace(0, len(frames) - 1, min(a.max_tiles, len(frames))).round().astype(int))
    contact_sheet(frames[idx], [f"t={i}" for i in idx], a.scale, a.cols).save(out)
    print(f"wrote {out} ({len(frames)} frames, {len(idx)} shown)")
    if a.gif is not None:
        gif = Path(a.gif) if a.gif else out.with_suffix(".gif")
        write_gif(frames, [f"t={i}" for i in range(len(frames))], gif, a.scale)
        print(f"wrote {gif}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
