"""Pendulum-v1: gymnax's dynamics (equal to Gymnasium's), true state (cos theta, sin theta, theta_dot).

Drawn as Gymnasium draws it, in grey: a rod from the centre, upright at theta = 0 and turning
anticlockwise with theta; a light disc marks the pivot so the rod's direction is unambiguous.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from gymnax.environments.classic_control.pendulum import Pendulum as GymnaxPendulum

from . import render
from .base import GymnaxEnv

ROD_LENGTH, ROD_WIDTH, PIVOT_WIDTH = 1.0, 0.2, 0.1
ROD, PIVOT, GROUND = 0.0, 0.8, 1.0


class Pendulum(GymnaxEnv):
    name = "pendulum"
    state_names = ("cos theta", "sin theta", "theta_dot")

    def __init__(self):
        super().__init__(GymnaxPendulum())

    def true_state(self, state):
        th = state.theta
        return jnp.stack([jnp.cos(th), jnp.sin(th), state.theta_dot]).astype(jnp.float32)

    def state_bounds(self, params):
        high = np.array([1.0, 1.0, params.max_speed], np.float32)
        return -high, high

    def canvas(self, size):
        return render.Canvas(size, center=(0.0, 0.0), half_extent=1.25)

    def background(self, canvas):
        return jnp.full((canvas.size, canvas.size), GROUND)

    def draw(self, state, canvas, background):
        xs, ys = canvas.grid()
        ox, oy = canvas.to_px(0.0, 0.0)
        tx, ty = canvas.to_px(-ROD_LENGTH * jnp.sin(state.theta), ROD_LENGTH * jnp.cos(state.theta))
        img = render.paint(background, ROD, render.sd_capsule(xs, ys, ox, oy, tx, ty, canvas.radius_px(ROD_WIDTH)))
        return render.paint(img, PIVOT, render.sd_circle(xs, ys, ox, oy, canvas.radius_px(PIVOT_WIDTH)))
