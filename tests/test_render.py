"""The SDF rasteriser against geometry, and each env's drawing against hand computations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from psrl_jax import envs
from psrl_jax.envs import acrobot, render

XS, YS = render.Canvas(64, (0.0, 0.0), 1.0).grid()


def test_rect_coverage_is_the_exact_area():
    alpha = render.rect_coverage(XS, YS, 30.3, 20.8, 5.5, 3.25)
    assert float(alpha.sum()) == pytest.approx(4 * 5.5 * 3.25, rel=1e-6)


def test_circle_coverage_area():
    alpha = render.coverage(render.sd_circle(XS, YS, 20.3, 30.7, 7.0))
    assert float(alpha.sum()) == pytest.approx(np.pi * 49, rel=0.01)


def test_capsule_coverage_area():
    a, b, r = (10.2, 12.9), (40.6, 30.1), 2.5
    length = np.hypot(b[0] - a[0], b[1] - a[1])
    alpha = render.coverage(render.sd_capsule(XS, YS, *a, *b, r))
    assert float(alpha.sum()) == pytest.approx(2 * r * length + np.pi * r * r, rel=0.01)


def test_oriented_box_area_and_axis():
    angle = 0.5
    ux, uy = np.cos(angle), np.sin(angle)
    alpha = np.asarray(render.coverage(render.sd_box(XS, YS, 32.0, 31.0, 12.0, 3.0, ux, uy)))
    assert alpha.sum() == pytest.approx(4 * 12 * 3, rel=0.02)
    # The principal axis of the covered pixels is the box's width axis.
    ys, xs = np.nonzero(alpha)
    w = alpha[ys, xs]
    cov = np.cov(np.stack([xs + 0.5, ys + 0.5]), aweights=w)
    evals, evecs = np.linalg.eigh(cov)
    major = evecs[:, -1]
    assert abs(major @ [ux, uy]) == pytest.approx(1.0, abs=1e-3)


def test_sub_pixel_moves_change_the_image():
    a = render.to_uint8(render.coverage(render.sd_circle(XS, YS, 20.0, 20.0, 3.0)))
    b = render.to_uint8(render.coverage(render.sd_circle(XS, YS, 20.1, 20.0, 3.0)))
    assert np.abs(np.asarray(a, int) - np.asarray(b, int)).sum() > 20


def test_to_uint8_rounds_and_clips():
    out = render.to_uint8(jnp.array([-0.5, 0.0, 0.5, 1.0, 2.0]))
    np.testing.assert_array_equal(out, [0, 0, 128, 255, 255])


def test_canvas_maps_world_to_pixels():
    c = render.Canvas(64, center=(1.0, 2.0), half_extent=4.0)
    assert c.scale == 8.0
    assert c.to_px(1.0, 2.0) == (32.0, 32.0)
    assert c.to_px(2.0, 3.0) == (40.0, 24.0)  # world y up, rows down
    assert c.radius_px(0.01) == 0.75  # thin parts keep MIN_WIDTH_PX


# ---- the envs' drawings ----------------------------------------------------------------


def _ink(env, env_state):
    """Where a frame differs from the static background: float[H, W] weights."""
    frame = np.asarray(env.render_env_state(env_state), float)
    background = np.asarray(render.to_uint8(jnp.asarray(env._background)), float)
    return np.abs(frame - background)


def _centroid(w):
    ys, xs = np.indices(w.shape) + 0.5
    return (w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()


def test_cartpole_cart_follows_x():
    env = envs.make("cartpole")
    _, state = env.reset(jax.random.key(0))
    upright = state.env_state.replace(theta=jnp.float32(0.0))
    cols = [_centroid(_ink(env, upright.replace(x=jnp.float32(x))))[0] for x in (-1.5, 0.0, 1.0)]
    scale = 64 / 5.2  # pixels per metre of the 5.2 m wide view
    np.testing.assert_allclose(np.diff(cols), [1.5 * scale, 1.0 * scale], atol=0.05)
    assert cols[1] == pytest.approx(32.0, abs=0.05)  # x = 0 at the centre, by symmetry


def test_cartpole_pole_leans_with_theta():
    env = envs.make("cartpole")
    _, state = env.reset(jax.random.key(0))
    s = state.env_state.replace(x=jnp.float32(0.0))
    # Rows above the cart's top (y = 0.125 m, row 36) hold only the pole.
    left, right = (_centroid(_ink(env, s.replace(theta=jnp.float32(t)))[:35])[0] for t in (-0.2, 0.2))
    # Its part above row 35 runs from about 0.15 m to 1 m out: mean 0.57 m, 0.57 sin(0.2) m across.
    offset = 0.57 * np.sin(0.2) * 64 / 5.2
    assert left == pytest.approx(32.0 - offset, abs=0.3) and right == pytest.approx(32.0 + offset, abs=0.3)


@pytest.mark.parametrize("theta", [0.0, 0.7, 2.0, -2.6])
def test_pendulum_rod_points_along_theta(theta):
    env = envs.make("pendulum")
    _, state = env.reset(jax.random.key(0))
    cx, cy = _centroid(_ink(env, state.env_state.replace(theta=jnp.float32(theta))))
    # Upright at theta = 0, anticlockwise with theta: tip at (-sin, cos) in world, rows down.
    angle = np.arctan2(-(cx - 32.0), -(cy - 32.0))
    assert np.angle(np.exp(1j * (angle - theta))) == pytest.approx(0.0, abs=0.03)


def test_acrobot_draws_both_links():
    env = envs.make("acrobot")
    _, state = env.reset(jax.random.key(0))
    s = state.env_state.replace(joint_angle1=jnp.float32(np.pi / 2), joint_angle2=jnp.float32(0.0))
    w = _ink(env, s)  # both links straight out to the right: a horizontal bar from the pivot
    scale = 64 / 4.4
    cx, cy = _centroid(w)
    # Link 1 (centre 0.5 m) and link 2 (centre 1.5 m) weigh by their contrast to the ground.
    ink1, ink2 = 1.0 - acrobot.LINK1, 1.0 - acrobot.LINK2
    expected = (0.5 * ink1 + 1.5 * ink2) / (ink1 + ink2)
    assert cx == pytest.approx(32.0 + expected * scale, abs=0.5) and cy == pytest.approx(32.0, abs=0.3)
    assert w[31:33, 32 + int(1.9 * scale)].max() > 100  # the far end of the second link


def test_mountaincar_car_moves_along_the_hill():
    env = envs.make("mountaincar")
    _, state = env.reset(jax.random.key(0))
    scale = 64 / 1.9
    for pos in (-1.0, -0.5, 0.3):
        cx, cy = _centroid(_ink(env, state.env_state.replace(position=jnp.float32(pos))))
        height, slope = 0.45 * np.sin(3 * pos) + 0.55, 1.35 * np.cos(3 * pos)
        # The car sits about 0.05 m out along the hill's normal from its contact point.
        nx, ny = np.array([-slope, 1.0]) / np.hypot(slope, 1.0) * 0.05
        assert cx == pytest.approx((pos + nx + 0.3) * scale + 32.0, abs=0.5)
        assert cy == pytest.approx((0.55 - height - ny) * scale + 32.0, abs=0.5)


def test_thin_parts_stay_visible_at_small_sizes():
    env = envs.make("cartpole", image_size=16)
    _, state = env.reset(jax.random.key(0))
    s = state.env_state.replace(theta=jnp.float32(0.15))
    pole = _ink(env, s)[:8]  # rows above the cart
    assert (pole.max(axis=1) > 40).sum() >= 3  # the pole shows in several rows


# ---- the frame stack -------------------------------------------------------------------


def test_frame_stack_shifts_and_refills_on_reset():
    env = envs.make("cartpole", image_size=24, frame_stack=3)
    obs, state = env.reset(jax.random.key(0))
    assert obs.shape == (3, 24, 24) and obs.dtype == jnp.uint8
    assert all(np.array_equal(obs[0], obs[i]) for i in range(3))
    np.testing.assert_array_equal(obs[-1], env.render_env_state(state.env_state))
    step = jax.jit(env.step)
    for t in range(3):
        new, state, *_ = step(jax.random.key(t + 1), state, 1)
        np.testing.assert_array_equal(new[:-1], obs[1:])
        np.testing.assert_array_equal(new[-1], env.render_env_state(state.env_state))
        assert not np.array_equal(new[-1], obs[-1])
        obs = new
    falling = state.replace(env_state=state.env_state.replace(theta=jnp.float32(0.25)))
    obs, state, _, terminated, *_ = step(jax.random.key(9), falling, 1)
    assert bool(terminated)
    first = env.render_env_state(state.env_state)
    assert all(np.array_equal(obs[i], first) for i in range(3))
    np.testing.assert_array_equal(env.true_state(state), env.env.true_state(state.env_state))


@pytest.mark.parametrize("modes", ["shift", "ring", "ring-then-shift"])
def test_frame_stack_over_many_episodes_equals_a_shifted_stack_by_hand(modes, monkeypatch):
    # 60 random steps of CartPole end several episodes and wrap the ring many times; each
    # observation must be the last L rendered frames, refilled with the first at every reset,
    # whether the stack is shifted (CPU), written as a ring (GPU), or a ring's state is carried
    # on by the shifting step (a checkpoint resumed on another backend).
    env, L = envs.make("cartpole", image_size=16, frame_stack=3), 3
    obs, state = env.reset(jax.random.key(0))
    steps = {}
    for mode in ("shift", "ring"):  # compiled now: `shifts_stack` is read when step is traced
        monkeypatch.setattr(envs.base, "shifts_stack", lambda m=mode: m == "shift")
        steps[mode] = jax.jit(env.step).lower(jax.random.key(0), state, jnp.int32(0)).compile()
    stack = [np.asarray(obs[-1])] * L
    ends = 0
    for t, key in enumerate(jax.random.split(jax.random.key(1), 60)):
        mode = modes if modes != "ring-then-shift" else ("ring" if t < 30 else "shift")
        k_act, k_step = jax.random.split(key)
        obs, state, _, terminated, truncated, _ = steps[mode](k_step, state, jax.random.randint(k_act, (), 0, 2))
        frame = np.asarray(env.render_env_state(state.env_state))
        stack = [frame] * L if terminated | truncated else stack[1:] + [frame]
        ends += bool(terminated | truncated)
        np.testing.assert_array_equal(obs, np.stack(stack), err_msg=f"step {t}")
    assert ends >= 2


# ---- the last action in the frame ------------------------------------------------------


def _corner(frame, side, dims):
    """The marker squares of a frame, one grey level per action dimension (checks each is flat)."""
    block = np.asarray(frame)[:side, :side * dims].reshape(side, dims, side)
    assert (block == block[:1, :, :1]).all()
    return block[0, :, 0]


def test_last_action_marks_the_corner_and_nothing_else():
    # 2 CartPole actions show as 255 * 1/3 and 2/3 rounded (85, 170), no action as 0; outside
    # the 2 x 2 corner (16 px: side max(2, 16 // 16)) every pixel is the plain env's.
    plain, marked = (envs.make("cartpole", image_size=16, frame_stack=2, last_action=f) for f in (False, True))
    obs, state = marked.reset(jax.random.key(0))
    ref, ref_state = plain.reset(jax.random.key(0))
    assert _corner(obs[-1], 2, 1).tolist() == [0]
    for t, action in enumerate([1, 0, 1]):
        obs, state, _, terminated, *_ = marked.step(jax.random.key(t), state, action)
        ref, ref_state, *_ = plain.step(jax.random.key(t), ref_state, action)
        assert not bool(terminated)
        assert _corner(obs[-1], 2, 1).tolist() == [(85, 170)[action]]
        assert _corner(obs[0], 2, 1).tolist() == [[0, 170, 85][t]]  # the frame before shows the action before
        outside = np.ones((16, 16), bool)
        outside[:2, :2] = False
        np.testing.assert_array_equal(np.asarray(obs)[:, outside], np.asarray(ref)[:, outside])
    falling = state.replace(env_state=state.env_state.replace(theta=jnp.float32(0.25)))
    obs, state, _, terminated, *_ = marked.step(jax.random.key(9), falling, 1)
    assert bool(terminated)
    assert _corner(obs[-1], 2, 1).tolist() == [0]  # the new episode's first frame: no action yet


def test_last_action_shows_each_box_dimension_between_its_bounds():
    # Pendulum's torque in [-2, 2] shows as 255 * (0.5 + 0.45 u / 2): -2 -> 13, 1 -> 185; the
    # Reacher's two torques in [-1, 1] as one level each, side by side.
    env = envs.make("pendulum", image_size=32, frame_stack=1, last_action=True)
    _, state = env.reset(jax.random.key(0))
    for u, level in [(-2.0, 13), (1.0, 185), (3.0, 242)]:  # beyond the bound: clipped, as the env clips it
        obs, *_ = env.step(jax.random.key(1), state, jnp.array([u]))
        assert _corner(obs[-1], 2, 1).tolist() == [level]
    marks = envs.PixelEnv(envs.make("reacher", pixels=False), 64, 1, last_action=True).action_marks(jnp.array([-1.0, 0.5]))
    np.testing.assert_allclose(marks, [0.05, 0.725], rtol=1e-6)
