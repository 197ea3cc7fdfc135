"""Acrobot-v1: gymnax's dynamics (Gymnasium's "book" RK4), true state
(cos t1, sin t1, cos t2, sin t2, t1_dot, t2_dot).

Drawn as Gymnasium draws it, in grey: two links hanging from a central pivot, joints marked,
and the goal line one link length above the pivot.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from gymnax.environments.classic_control.acrobot import Acrobot as GymnaxAcrobot

from . import render
from .base import GymnaxEnv

LINK_WIDTH = 0.15
JOINT_WIDTH = 0.1
LINK1, LINK2, JOINT, GOAL, GROUND = 0.2, 0.45, 0.75, 0.0, 1.0


class Acrobot(GymnaxEnv):
    name = "acrobot"
    state_names = ("cos t1", "sin t1", "cos t2", "sin t2", "t1_dot", "t2_dot")

    def __init__(self):
        super().__init__(GymnaxAcrobot())

    def true_state(self, state):
        t1, t2 = state.joint_angle1, state.joint_angle2
        s = [jnp.cos(t1), jnp.sin(t1), jnp.cos(t2), jnp.sin(t2), state.velocity_1, state.velocity_2]
        return jnp.stack(s).astype(jnp.float32)

    def state_bounds(self, params):
        high = np.array([1, 1, 1, 1, params.max_vel_1, params.max_vel_2], np.float32)
        return -high, high

    def canvas(self, size):
        return render.Canvas(size, center=(0.0, 0.0), half_extent=2.2)

    def background(self, canvas):
        xs, ys = canvas.grid()
        _, goal_y = canvas.to_px(0.0, 1.0)
        goal = render.sd_box(xs, ys, 0.5 * canvas.size, goal_y, canvas.size, canvas.radius_px(0.0))
        return render.paint(jnp.full((canvas.size, canvas.size), GROUND), GOAL, goal)

    def draw(self, state, canvas, background):
        xs, ys = canvas.grid()
        p = self.dynamics.default_params
        t1, t12 = state.joint_angle1, state.joint_angle1 + state.joint_angle2
        x1, y1 = p.link_length_1 * jnp.sin(t1), -p.link_length_1 * jnp.cos(t1)
        x2, y2 = x1 + p.link_length_2 * jnp.sin(t12), y1 - p.link_length_2 * jnp.cos(t12)
        (ox, oy), (ax, ay), (bx, by) = canvas.to_px(0.0, 0.0), canvas.to_px(x1, y1), canvas.to_px(x2, y2)
        r_link, r_joint = canvas.radius_px(LINK_WIDTH), canvas.radius_px(JOINT_WIDTH)
        img = render.paint(background, LINK1, render.sd_capsule(xs, ys, ox, oy, ax, ay, r_link))
        img = render.paint(img, LINK2, render.sd_capsule(xs, ys, ax, ay, bx, by, r_link))
        img = render.paint(img, JOINT, render.sd_circle(xs, ys, ox, oy, r_joint))
        return render.paint(img, JOINT, render.sd_circle(xs, ys, ax, ay, r_joint))
