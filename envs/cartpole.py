"""CartPole-v1: gymnax's dynamics (equal to Gymnasium's), true state (x, x_dot, theta, theta_dot).

Drawn as Gymnasium draws it, in grey: a black cart on a black track, a pole hinged at an
axle a quarter of the cart height above the cart's centre, on a white ground.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from gymnax.environments.classic_control.cartpole import CartPole as GymnaxCartPole

from . import render
from .base import GymnaxEnv

CART_HALF = (0.25, 0.125)  # half width, half height (m)
AXLE_Y = CART_HALF[1] / 2
POLE_LENGTH = 1.0  # Gymnasium draws 2 * length
POLE_WIDTH = 0.1
CART, POLE, AXLE, TRACK, GROUND = 0.0, 0.63, 0.4, 0.0, 1.0


class CartPole(GymnaxEnv):
    name = "cartpole"
    state_names = ("x", "x_dot", "theta", "theta_dot")

    def __init__(self):
        super().__init__(GymnaxCartPole())

    def true_state(self, state):
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot]).astype(jnp.float32)

    def state_bounds(self, params):
        high = np.array(
            [2 * params.x_threshold, np.inf, 2 * params.theta_threshold_radians, np.inf],
            np.float32,
        )
        return -high, high

    def canvas(self, size):
        return render.Canvas(size, center=(0.0, 0.45), half_extent=2.6)

    def background(self, canvas):
        xs, ys = canvas.grid()
        _, track_y = canvas.to_px(0.0, -CART_HALF[1])
        track = render.sd_box(xs, ys, 0.5 * canvas.size, track_y, canvas.size, canvas.radius_px(0.0))
        return render.paint(jnp.full((canvas.size, canvas.size), GROUND), TRACK, track)

    def draw(self, state, canvas, background):
        xs, ys = canvas.grid()
        s = canvas.scale
        cx, cy = canvas.to_px(state.x, 0.0)
        ax, ay = canvas.to_px(state.x, AXLE_Y)
        tip = (state.x + POLE_LENGTH * jnp.sin(state.theta), AXLE_Y + POLE_LENGTH * jnp.cos(state.theta))
        tx, ty = canvas.to_px(*tip)
        r_pole = canvas.radius_px(POLE_WIDTH)
        img = render.over(background, CART, render.rect_coverage(xs, ys, cx, cy, CART_HALF[0] * s, CART_HALF[1] * s))
        img = render.paint(img, POLE, render.sd_capsule(xs, ys, ax, ay, tx, ty, r_pole))
        return render.paint(img, AXLE, render.sd_circle(xs, ys, ax, ay, r_pole))
