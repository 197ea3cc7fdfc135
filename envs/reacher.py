"""Reacher (Gym Reacher-v4 style) on MuJoCo MJX: a two-link planar arm reaching a target.

Physics: the Gym Reacher arm, `MJCF` below, stepped by MJX's JAX implementation. Links of
0.1 m and 0.11 m (shoulder to elbow, elbow to fingertip), hinge joints with armature 1 and
damping 1, the elbow limited to +-3 rad; motors of gear 200 with ctrl clamped to [-1, 1];
RK4 at timestep 0.01 s, 2 substeps per env step (dt 0.02 s); 50-step episodes, never
terminated. The target sits on two slide joints (x, y) and never moves: its velocity is
zero and no force acts along its slides. No geom collides, as in Gym (there every contype is 0).

True state float32[11], Gym Reacher-v4's observation:
    [cos q1, cos q2, sin q1, sin q2, target x, target y, q1_dot, q2_dot,
     (fingertip - target) x, y, z]
angles in rad, positions in m, velocities in rad/s; z is always 0 (both at height 0.01).
Positions come from MJX forward kinematics of the current joint positions. (Gym reads
`data.xpos` after `mj_step`, which lags the joint positions by part of a substep.)

Reward: -|fingertip - target| - sum(action^2). The distance is measured before the physics
step, as in Gym Reacher-v4, the version whose observation this is and whose returns the
"solved" mark (-3.75) refers to; so the reward is a function of the observed state s_t and
the action a_t: r = -|s_t[8:11]| - |a_t|^2. (Gymnasium v5 and brax measure after.) As in Gym,
the penalty uses the action as given, while the motors see it clamped to [-1, 1].

Reset, as Gym: joint angles uniform in +-0.1 rad, joint velocities uniform in +-0.005
rad/s, the target uniform over the disc of radius 0.2 m (polar sampling) with zero velocity.

Pixels: a top-down orthographic view of +-0.3 m around the shoulder, in grey: the arena
border (Gym's walls, static), both links as capsules, the target and the fingertip as discs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from gymnax.environments import spaces
from mujoco import mjx

from . import render
from .base import Env

MJCF = """
<mujoco model="psrl-reacher">
  <compiler angle="radian" inertiafromgeom="true"/>
  <!-- Solver settings for MJX; with them the C engine steps exactly as with Gym's defaults
       (tests/test_reacher.py). The elbow limit is the only constraint: the C engine's line search never
       needs more than 3 iterations, and MJX under vmap runs all ls_iterations (50 by
       default: half the step time). Warm starts make MJX's float32 solver stop early next
       to the limit (errors of 1e-3 rad/s in the shoulder's velocity); cold, it agrees with the
       C engine to float32 precision. -->
  <option timestep="0.01" integrator="RK4" gravity="0 0 -9.81" ls_iterations="4">
    <flag warmstart="disable"/>
  </option>
  <default>
    <joint armature="1" damping="1"/>
    <geom contype="0" conaffinity="0" density="1000"/>
  </default>
  <worldbody>
    <body name="upper_arm" pos="0 0 0.01">
      <joint name="shoulder" type="hinge" axis="0 0 1"/>
      <geom name="upper_link" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
      <body name="forearm" pos="0.1 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" limited="true" range="-3 3"/>
        <geom name="fore_link" type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
        <body name="fingertip" pos="0.11 0 0">
          <geom name="fingertip" type="sphere" size="0.01"/>
        </body>
      </body>
    </body>
    <!-- Slide joints from the origin, so the target's qpos is its world x, y. Gym limits
         them to +-0.27; a target that never moves never reaches a limit, so none here. -->
    <body name="target" pos="0 0 0.01">
      <joint name="target_x" type="slide" axis="1 0 0" armature="0" damping="0"/>
      <joint name="target_y" type="slide" axis="0 1 0" armature="0" damping="0"/>
      <geom name="target" type="sphere" size="0.009"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="200" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="elbow" gear="200" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""
N_SUBSTEPS = 2
EPISODE_STEPS = 50
ARM_NOISE, VEL_NOISE, TARGET_RADIUS = 0.1, 0.005, 0.2

HALF_EXTENT = 0.3
WALL_AT, WALL_WIDTH = 0.3, 0.04  # Gym's border: capsules of radius 0.02 along |x|, |y| = 0.3
# Drawn widths (m): links as the model's capsules; the discs larger than the model's spheres,
# so that at 64 px the target is about 5 px across and still shows as a ring around the
# fingertip when it is reached.
LINK_WIDTH, FINGERTIP_WIDTH, TARGET_WIDTH = 0.02, 0.03, 0.05
# The fingertip is the darkest layer, so only its fully covered pixels are black.
GROUND, WALL, UPPER_LINK, FORE_LINK, TARGET, FINGERTIP = 1.0, 0.7, 0.45, 0.65, 0.25, 0.0


@struct.dataclass
class EnvParams:
    max_steps_in_episode: int = EPISODE_STEPS


@struct.dataclass
class ReacherState:
    """qpos float32[4]: shoulder, elbow angles (rad), target x, y (m); qvel float32[4] their
    rates; time int32[] steps since reset. Only what the next step needs: the rest of the MJX
    data is recomputed from these."""

    qpos: jax.Array
    qvel: jax.Array
    time: jax.Array


class Reacher(Env):
    """True state float32[11], action float32[2], state `ReacherState`."""

    name = "reacher"
    state_names = ("cos q1", "cos q2", "sin q1", "sin q2", "target x", "target y", "q1_dot", "q2_dot",
                   "tip - target x", "tip - target y", "tip - target z")

    def __init__(self):
        self.mj_model = mujoco.MjModel.from_xml_string(MJCF)
        self.model = mjx.put_model(self.mj_model, impl="jax")
        # Every step fills this template's qpos, qvel and ctrl; mjx.step recomputes the rest.
        self._data = mjx.make_data(self.model, impl="jax")
        body = lambda name: mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        self._bodies = {name: body(name) for name in ("upper_arm", "forearm", "fingertip", "target")}

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def reset_state(self, key, params) -> ReacherState:
        k_arm, k_r, k_angle, k_vel = jax.random.split(key, 4)
        arm = jax.random.uniform(k_arm, (2,), minval=-ARM_NOISE, maxval=ARM_NOISE)
        # sqrt: the radius of a point uniform over a disc has density proportional to r.
        r = TARGET_RADIUS * jnp.sqrt(jax.random.uniform(k_r))
        angle = jax.random.uniform(k_angle, maxval=2.0 * jnp.pi)
        qpos = jnp.concatenate([arm, jnp.stack([r * jnp.cos(angle), r * jnp.sin(angle)])])
        arm_vel = jax.random.uniform(k_vel, (2,), minval=-VEL_NOISE, maxval=VEL_NOISE)
        qvel = jnp.concatenate([arm_vel, jnp.zeros(2)])
        return ReacherState(qpos=qpos, qvel=qvel, time=jnp.int32(0))

    def step_state(self, key, state, action, params):
        """action float32[2] (torques / 200, clamped to [-1, 1]) -> (state, reward f32[], False)."""
        action = jnp.asarray(action, jnp.float32)
        distance = jnp.linalg.norm(self.true_state(state)[8:])  # before the step: Gym v4
        d = self._data.replace(qpos=state.qpos, qvel=state.qvel, ctrl=action)
        # A loop, not unrolled: each substep is four RK4 stages, and the loop compiles faster.
        d = jax.lax.fori_loop(0, N_SUBSTEPS, lambda _, d: mjx.step(self.model, d), d)
        reward = -distance - jnp.sum(jnp.square(action))
        return ReacherState(qpos=d.qpos, qvel=d.qvel, time=state.time + 1), reward, jnp.bool_(False)

    def _positions(self, qpos) -> dict[str, jax.Array]:
        """World positions float32[3] of the arm's bodies and the target, from qpos float32[4]."""
        xpos = mjx.kinematics(self.model, self._data.replace(qpos=qpos)).xpos
        return {name: xpos[i] for name, i in self._bodies.items()}

    def true_state(self, state) -> jax.Array:
        q, p = state.qpos[:2], self._positions(state.qpos)
        parts = [jnp.cos(q), jnp.sin(q), state.qpos[2:], state.qvel[:2], p["fingertip"] - p["target"]]
        return jnp.concatenate(parts).astype(jnp.float32)

    def action_space(self, params=None):
        low, high = np.asarray(self.mj_model.actuator_ctrlrange, np.float32).T
        return spaces.Box(low, high, (2,), jnp.float32)

    def state_bounds(self, params):
        high = np.full(self.state_size, np.inf, np.float32)  # unbounded, as Gym's observation space
        return -high, high

    def canvas(self, size):
        return render.Canvas(size, center=(0.0, 0.0), half_extent=HALF_EXTENT)

    def background(self, canvas):
        xs, ys = canvas.grid()
        corners = [canvas.to_px(sx * WALL_AT, sy * WALL_AT) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        r = canvas.radius_px(WALL_WIDTH)
        walls = [render.sd_capsule(xs, ys, *a, *b, r) for a, b in zip(corners, corners[1:] + corners[:1])]
        ground = jnp.full((canvas.size, canvas.size), GROUND)
        return render.paint(ground, WALL, jnp.min(jnp.stack(walls), axis=0))

    def draw(self, state, canvas, background):
        xs, ys = canvas.grid()
        px = {name: canvas.to_px(p[0], p[1]) for name, p in self._positions(state.qpos).items()}
        r_link, r_target, r_tip = (canvas.radius_px(w) for w in (LINK_WIDTH, TARGET_WIDTH, FINGERTIP_WIDTH))
        # The target over the links, so that they never hide it; the fingertip over everything.
        shoulder, elbow, tip = px["upper_arm"], px["forearm"], px["fingertip"]
        img = render.paint(background, UPPER_LINK, render.sd_capsule(xs, ys, *shoulder, *elbow, r_link))
        img = render.paint(img, FORE_LINK, render.sd_capsule(xs, ys, *elbow, *tip, r_link))
        img = render.paint(img, TARGET, render.sd_circle(xs, ys, *px["target"], r_target))
        return render.paint(img, FINGERTIP, render.sd_circle(xs, ys, *tip, r_tip))
