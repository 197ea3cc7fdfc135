"""Reacher on MJX against MuJoCo's C engine, Gym's own model file and hand computations.

References: the C engine (float64) stepping our MJCF, and stepping Gymnasium's reacher.xml;
Gym's observation formula applied to the C engine's data; forward kinematics by hand with
link lengths 0.1 and 0.11 m; the Canvas map written out by hand. One vmapped step over B
envs is compiled once and serves every test that steps.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from psrl_jax import envs
from psrl_jax.envs import reacher

B = 4
L1, L2 = 0.1, 0.11  # Gym's shoulder-elbow and elbow-fingertip lengths (m)
GYM_XML = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "reacher.xml"


@pytest.fixture(scope="module")
def env():
    return envs.make("reacher", pixels=False)


@pytest.fixture(scope="module")
def step(env):
    return jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="module")
def resets(env):
    """4000 reset states from one compiled vmapped reset."""
    return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 4000))


def hand_true_state(qpos, qvel):
    """Gym's observation by hand from joint positions: float64[..., 11]."""
    q1, q2, tx, ty = np.moveaxis(np.asarray(qpos, np.float64), -1, 0)
    tip_x = L1 * np.cos(q1) + L2 * np.cos(q1 + q2)
    tip_y = L1 * np.sin(q1) + L2 * np.sin(q1 + q2)
    qvel = np.asarray(qvel, np.float64)
    cols = [np.cos(q1), np.cos(q2), np.sin(q1), np.sin(q2), tx, ty, qvel[..., 0], qvel[..., 1],
            tip_x - tx, tip_y - ty, np.zeros_like(q1)]
    return np.stack(cols, axis=-1)


def c_observation(m, d):
    """Gym Reacher-v4's `_get_obs` on C data, with the kinematics of its current qpos."""
    mujoco.mj_kinematics(m, d)
    tip = d.body("fingertip").xpos - d.body("target").xpos
    return np.concatenate([np.cos(d.qpos[:2]), np.sin(d.qpos[:2]), d.qpos[2:], d.qvel[:2], tip])


def assert_true_state_close(actual, expected, where=""):
    """float32 MJX against the float64 C engine: velocities (columns 6, 7) agree to 1e-4 rad/s."""
    pos = np.r_[0:6, 8:11]
    np.testing.assert_allclose(np.asarray(actual)[..., pos], expected[..., pos], rtol=1e-5, atol=1e-5, err_msg=where)
    np.testing.assert_allclose(np.asarray(actual)[..., 6:8], expected[..., 6:8], rtol=1e-5, atol=1e-4, err_msg=where)


def c_set_state(m, d, qpos, qvel):
    mujoco.mj_resetData(m, d)
    d.qpos[:] = np.asarray(qpos, np.float64)
    d.qvel[:] = np.asarray(qvel, np.float64)


def c_env_step(m, d, action):
    d.ctrl[:] = action
    for _ in range(2):  # 2 substeps of 0.01 s per env step
        mujoco.mj_step(m, d)


def _actions(rng, t):
    """Random actions, some beyond [-1, 1]; early in each episode the elbow is pushed one way
    in half the envs and the other way in the rest, so its +-3 rad limit is reached."""
    a = rng.uniform(-1.2, 1.2, size=(B, 2))
    if t % 50 < 20:
        a[:, 1] = np.clip(a[:, 1] + np.where(np.arange(B) % 2 == 0, 0.8, -0.8), -1.2, 1.2)
    return a.astype(np.float32)


def test_model_steps_like_gyms_reacher_xml():
    """C engine on our MJCF and on Gymnasium's own reacher.xml: the same trajectories."""
    ours, gyms = mujoco.MjModel.from_xml_string(reacher.MJCF), mujoco.MjModel.from_xml_path(str(GYM_XML))
    d_ours, d_gym = mujoco.MjData(ours), mujoco.MjData(gyms)
    rng = np.random.default_rng(0)
    elbow = []
    for episode in range(B):
        qpos = np.r_[rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.14, 0.14, 2)]
        qvel = np.r_[rng.uniform(-0.005, 0.005, 2), 0.0, 0.0]
        c_set_state(ours, d_ours, qpos, qvel)
        c_set_state(gyms, d_gym, qpos, qvel)
        for t in range(50):
            a = _actions(rng, t)[episode]
            c_env_step(ours, d_ours, a)
            c_env_step(gyms, d_gym, a)
            np.testing.assert_allclose(d_ours.qpos, d_gym.qpos, atol=1e-9)
            np.testing.assert_allclose(d_ours.qvel, d_gym.qvel, atol=1e-7)
            np.testing.assert_allclose(c_observation(ours, d_ours), c_observation(gyms, d_gym), atol=1e-9)
            elbow.append(d_ours.qpos[1])
    assert max(elbow) > 3.0 and min(elbow) < -3.0  # both elbow limits were hit


def test_mjx_matches_mujoco_c_engine(env, step, resets):
    """Two episodes of B envs, through the auto-reset, against the C engine stepping the same
    model: joint positions and velocities, true state (Gym's formula on C data) and reward."""
    m = mujoco.MjModel.from_xml_string(reacher.MJCF)
    data = [mujoco.MjData(m) for _ in range(B)]
    state = jax.tree.map(lambda x: x[:B], resets[1])
    for i, d in enumerate(data):
        c_set_state(m, d, state.qpos[i], state.qvel[i])
    rng = np.random.default_rng(1)
    key = jax.random.key(1)
    elbow = []
    for t in range(100):
        a = _actions(rng, t)
        distance = [np.linalg.norm(c_observation(m, d)[8:]) for d in data]
        for i, d in enumerate(data):
            c_env_step(m, d, a[i])
        key, k = jax.random.split(key)
        obs, state, reward, terminated, truncated, info = step(jax.random.split(k, B), state, jnp.asarray(a))
        where = f"step {t}"
        expected = np.stack([c_observation(m, d) for d in data])
        assert_true_state_close(info["state"], expected, where)
        np.testing.assert_allclose(reward, -np.array(distance) - (a.astype(np.float64) ** 2).sum(1),
                                   rtol=1e-5, atol=1e-5, err_msg=where)
        assert not np.any(terminated), where
        assert np.all(truncated == (t % 50 == 49)), where  # exactly 50 steps an episode
        if t % 50 == 49:  # auto-reset: a new episode from time 0; the C engine follows it
            assert np.all(state.time == 0), where
            for i, d in enumerate(data):
                c_set_state(m, d, state.qpos[i], state.qvel[i])
        else:
            assert np.all(state.time == t % 50 + 1), where
            np.testing.assert_allclose(state.qpos, np.stack([d.qpos for d in data]), rtol=1e-5, atol=1e-5,
                                       err_msg=where)
            np.testing.assert_allclose(state.qvel, np.stack([d.qvel for d in data]), rtol=1e-5, atol=1e-4,
                                       err_msg=where)
        np.testing.assert_allclose(obs, hand_true_state(state.qpos, state.qvel), rtol=1e-5, atol=1e-6, err_msg=where)
        elbow += [d.qpos[1] for d in data]
    assert max(elbow) > 3.0 and min(elbow) < -3.0  # the elbow's limit constraint was exercised


def test_true_state_is_the_forward_kinematics_of_the_joints(env):
    rng = np.random.default_rng(2)
    n = 64
    qpos = np.c_[rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-0.2, 0.2, (n, 2))]
    qvel = rng.uniform(-20, 20, (n, 4))
    qvel[:, 2:] = 0
    states = reacher.ReacherState(qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32),
                                  time=jnp.zeros(n, jnp.int32))
    s = jax.jit(jax.vmap(env.true_state))(states)
    assert s.shape == (n, 11) and s.dtype == jnp.float32
    np.testing.assert_allclose(s, hand_true_state(np.asarray(states.qpos), np.asarray(states.qvel)),
                               rtol=1e-5, atol=2e-7)


def test_reward_is_minus_distance_before_the_step_minus_action_squared(env, step, resets):
    state = jax.tree.map(lambda x: x[:B], resets[1])
    qpos = np.array([[0.3, -1.0, 0.1, 0.15], [2.0, 2.5, -0.05, 0.0], [-1.0, 0.0, 0.0, 0.0],
                     [0.0, -2.9, 0.12, -0.12]], np.float32)
    state = state.replace(qpos=jnp.asarray(qpos))
    a = np.array([[0.5, -0.5], [1.5, -2.0], [0.0, 0.0], [-1.0, 0.3]], np.float32)  # beyond [-1, 1]: still a^2
    _, _, reward, *_ = step(jax.random.split(jax.random.key(3), B), state, jnp.asarray(a))
    tip_to_target = hand_true_state(qpos, np.zeros((B, 4)))[:, 8:]
    expected = -np.linalg.norm(tip_to_target, axis=1) - (a.astype(np.float64) ** 2).sum(1)
    np.testing.assert_allclose(reward, expected, rtol=1e-5, atol=1e-6)


def test_truncation_at_50_steps_and_auto_reset(env, step, resets):
    state = jax.tree.map(lambda x: x[:B], resets[1])
    assert env.default_params.max_steps_in_episode == 50
    state = state.replace(time=jnp.array([0, 48, 49, 49], jnp.int32))
    a = jnp.zeros((B, 2))
    obs, new, _, terminated, truncated, info = step(jax.random.split(jax.random.key(4), B), state, a)
    np.testing.assert_array_equal(truncated, [False, False, True, True])
    np.testing.assert_array_equal(terminated, [False] * B)
    np.testing.assert_array_equal(new.time, [1, 49, 0, 0])
    ended = np.asarray(new.qpos[2:])
    assert np.all(np.abs(ended[:, :2]) <= 0.1) and np.all(np.linalg.norm(ended[:, 2:], axis=1) < 0.2)
    np.testing.assert_allclose(obs, hand_true_state(new.qpos, new.qvel), rtol=1e-5, atol=1e-6)
    # info["state"] is the state the step reached, before the reset: its targets are the old ones.
    np.testing.assert_array_equal(info["state"][:, 4:6], state.qpos[:, 2:])
    assert not np.allclose(info["state"][2:, 4:6], obs[2:, 4:6])


def test_reset_distribution(resets):
    obs, state = resets
    qpos, qvel = np.asarray(state.qpos, np.float64), np.asarray(state.qvel, np.float64)
    assert np.all(np.asarray(state.time) == 0)
    for x, bound in ((qpos[:, :2], 0.1), (qvel[:, :2], 0.005)):  # uniform in +-bound, each
        assert np.all(np.abs(x) <= bound) and np.all(x.min(0) < -0.97 * bound) and np.all(x.max(0) > 0.97 * bound)
        np.testing.assert_allclose(np.abs(x).mean(0), bound / 2, rtol=0.05)
    np.testing.assert_array_equal(qvel[:, 2:], 0.0)
    # Uniform over the disc of radius 0.2: (r / 0.2)^2 and the polar angle are uniform.
    target = qpos[:, 2:]
    r2 = (target ** 2).sum(1) / 0.2 ** 2
    assert r2.max() < 1.0
    deciles = np.histogram(r2, bins=10, range=(0, 1))[0] / len(r2)
    np.testing.assert_allclose(deciles, 0.1, atol=0.02)
    octants = np.histogram(np.arctan2(target[:, 1], target[:, 0]), bins=8, range=(-np.pi, np.pi))[0] / len(r2)
    np.testing.assert_allclose(octants, 1 / 8, atol=0.02)
    np.testing.assert_allclose(obs, hand_true_state(qpos, qvel), rtol=1e-5, atol=1e-6)


# ---- pixels ------------------------------------------------------------------------------

SIZE = 128  # big enough that the fingertip disc has a couple of dozen fully black pixels


@pytest.fixture(scope="module")
def pixel_env():
    return envs.make("reacher", image_size=SIZE, frame_stack=2)


@pytest.fixture(scope="module")
def pixel_reset(pixel_env):
    return jax.jit(pixel_env.reset)(jax.random.key(5))


@pytest.fixture(scope="module")
def render(pixel_env):
    return jax.jit(pixel_env.render_env_state)


def _to_px(x, y):
    """World (m) -> pixel (column, row) by hand: +-0.3 m around the shoulder, rows down."""
    scale = SIZE / 0.6
    return SIZE / 2 + x * scale, SIZE / 2 - y * scale


def _state(env_state, q1, q2, tx, ty):
    return env_state.replace(qpos=jnp.array([q1, q2, tx, ty], jnp.float32))


def test_pixel_observations_are_uint8_frame_stacks(pixel_env, pixel_reset):
    obs, _ = pixel_reset
    assert obs.shape == (2, SIZE, SIZE) and obs.dtype == jnp.uint8
    assert pixel_env.observation_space().shape == (2, SIZE, SIZE)
    # The arena border: a grey frame around the white ground.
    frame = np.asarray(obs[-1])
    assert frame[0, SIZE // 2] < 200 and frame[SIZE // 2, -1] < 200 and frame[10, 10] == 255


def test_fingertip_pixels_follow_the_arm(pixel_reset, render):
    _, state = pixel_reset
    rng = np.random.default_rng(7)
    for _ in range(8):
        q1, q2 = rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3)
        tip = np.array([L1 * np.cos(q1) + L2 * np.cos(q1 + q2), L1 * np.sin(q1) + L2 * np.sin(q1 + q2)])
        frame = np.asarray(render(_state(state.env_state, q1, q2, *(-0.8 * tip))))  # target across the arena
        rows, cols = np.nonzero(frame == 0)  # the fingertip is the only black layer
        assert len(rows) > 10
        centroid = cols.mean() + 0.5, rows.mean() + 0.5
        np.testing.assert_allclose(centroid, _to_px(*tip), atol=0.35, err_msg=f"q = {q1:.2f}, {q2:.2f}")


def test_target_disc_is_drawn_at_the_target(pixel_reset, render):
    _, state = pixel_reset
    arm = (0.5, 1.0)  # the arm up and to the left; the targets on the open ground
    for target, elsewhere in (((0.15, -0.1), (-0.1, -0.15)), ((-0.05, -0.19), (0.19, 0.02))):
        a = np.asarray(render(_state(state.env_state, *arm, *target)), float)
        b = np.asarray(render(_state(state.env_state, *arm, *elsewhere)), float)
        w = np.clip(b - a, 0, None)  # darker in a than in b: the target's disc in a
        rows, cols = np.indices(w.shape) + 0.5
        centroid = (w * cols).sum() / w.sum(), (w * rows).sum() / w.sum()
        np.testing.assert_allclose(centroid, _to_px(*target), atol=0.05)
        radius_px = np.sqrt(w.sum() / (255 * (1 - reacher.TARGET)) / np.pi)  # its area, by ink
        assert radius_px == pytest.approx(0.5 * reacher.TARGET_WIDTH * SIZE / 0.6, rel=0.02)
