"""`psrl_jax.envs.show` writes what it says; `psrl_jax.envs.bench` consumes every pixel it reports."""

from __future__ import annotations

import json

import jax
import numpy as np
from PIL import Image

from psrl_jax import envs
from psrl_jax.envs import bench, pictures, show


def test_show_writes_a_contact_sheet_and_a_gif(tmp_path):
    out = tmp_path / "pendulum.png"
    assert show.main(["--env", "pendulum", "--out", str(out), "--gif", "--steps", "9", "--scale", "2",
                      "--cols", "4", "--image-size", "16", "--last-action"]) == 0
    sheet = Image.open(out)
    tile_w, tile_h = 16 * 2 + pictures.GAP, 16 * 2 + pictures.LABEL_PX + pictures.GAP
    assert sheet.size == (4 * tile_w + pictures.GAP, 3 * tile_h + pictures.GAP)  # 10 frames: 3 rows of 4
    # --last-action: the first frame's corner is black (no action yet), the next shows a torque
    # in [-2, 2] as a grey in [13, 242] (0.05 to 0.95), where the plain frame is white.
    corner = [sheet.getpixel((pictures.GAP + i * tile_w, pictures.GAP)) for i in range(2)]
    assert corner[0] == 0 and 13 <= corner[1] <= 242
    gif = Image.open(tmp_path / "pendulum.gif")
    assert gif.n_frames == 10 and gif.size == (tile_w + pictures.GAP, tile_h + pictures.GAP)  # each frame labelled


def test_show_all_puts_one_frame_of_each_env_side_by_side(tmp_path):
    out = tmp_path / "envs.png"
    assert show.main(["--env", "all", "--out", str(out), "--scale", "1", "--image-size", "16"]) == 0
    assert Image.open(out).size[0] == len(envs.names()) * (16 + pictures.GAP) + pictures.GAP


def test_bench_checksum_is_the_sum_of_every_observed_pixel():
    env = envs.make("mountaincar", image_size=16, frame_stack=2)
    batch, steps = 3, 5
    got = int(jax.jit(bench.rollout_checksum(env, batch, steps))(jax.random.key(7)))
    # The same rollout by hand, step by step, summing the frames in int64.
    space = env.action_space()
    key, k_reset = jax.random.split(jax.random.key(7))
    _, state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))
    total = 0
    for _ in range(steps):
        key, k_act, k_step = jax.random.split(key, 3)
        action = jax.vmap(space.sample)(jax.random.split(k_act, batch))
        obs, state, *_ = jax.vmap(env.step)(jax.random.split(k_step, batch), state, action)
        total += int(np.asarray(obs, np.int64).sum())
    assert total > 0 and got == total % 2**32


def test_bench_cli_reports_frames_per_second(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--envs", "pendulum", "--batch", "2", "--steps", "3", "--repeats", "1",
                       "--image-size", "16", "--no-baseline", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["results"]
    assert [r["env"] for r in rows] == ["pendulum"] and rows[0]["frames_per_s"] > 0
    assert rows[0]["reset_step_compile_s"] > 0
    assert "pendulum" in capsys.readouterr().out
