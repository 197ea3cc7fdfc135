"""MountainCar-v0: gymnax's dynamics (equal to Gymnasium's), true state (position, velocity).

Drawn as Gymnasium draws it, in grey: the hill y = 0.45 sin(3x) + 0.55 filled below the
curve, the goal flag at x = 0.5, and a car (body and two wheels) aligned with the slope.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from gymnax.environments.classic_control.mountain_car import MountainCar as GymnaxMountainCar

from . import render
from .base import GymnaxEnv

CAR_HALF = (0.09, 0.035)
WHEEL_RADIUS = 0.025
FLAG_X, FLAG_HEIGHT = 0.5, 0.15
CAR, WHEEL, HILL, FLAG, SKY = 0.0, 0.45, 0.75, 0.0, 1.0


def height(x):
    return 0.45 * jnp.sin(3.0 * x) + 0.55


def slope(x):
    return 1.35 * jnp.cos(3.0 * x)


class MountainCar(GymnaxEnv):
    name = "mountaincar"
    state_names = ("position", "velocity")

    def __init__(self):
        super().__init__(GymnaxMountainCar())

    def true_state(self, state):
        return jnp.stack([state.position, state.velocity]).astype(jnp.float32)

    def state_bounds(self, params):
        low = np.array([params.min_position, -params.max_speed], np.float32)
        high = np.array([params.max_position, params.max_speed], np.float32)
        return low, high

    def canvas(self, size):
        return render.Canvas(size, center=(-0.3, 0.55), half_extent=0.95)

    def background(self, canvas):
        xs, ys = canvas.grid()
        s = canvas.scale
        wx = (xs - 0.5 * canvas.size) / s + canvas.center[0]  # world x of each column
        _, hill_row = canvas.to_px(wx, height(wx))
        # Vertical distance to the curve, scaled to the normal distance by cos(slope).
        hill = (hill_row - ys) / jnp.sqrt(1.0 + slope(wx) ** 2)
        img = render.paint(jnp.full((canvas.size, canvas.size), SKY), HILL, hill)
        fx, fy0 = canvas.to_px(FLAG_X, height(FLAG_X))
        _, fy1 = canvas.to_px(FLAG_X, height(FLAG_X) + FLAG_HEIGHT)
        img = render.paint(img, FLAG, render.sd_capsule(xs, ys, fx, fy0, fx, fy1, canvas.radius_px(0.0)))
        flag = render.sd_box(xs, ys, fx + 0.04 * s, fy1 + 0.02 * s, 0.04 * s, 0.02 * s)
        return render.paint(img, FLAG, flag)

    def draw(self, state, canvas, background):
        xs, ys = canvas.grid()
        s = canvas.scale
        x = state.position
        k = slope(x)
        norm = jnp.sqrt(1.0 + k * k)
        ux, uy = 1.0 / norm, k / norm  # along the slope (world)
        nx, ny = -uy, ux  # normal to the slope (world)
        lift = WHEEL_RADIUS + CAR_HALF[1]
        bx, by = canvas.to_px(x + nx * lift, height(x) + ny * lift)
        # World y points up, pixel rows down: the pixel-space axis is (ux, -uy).
        img = render.paint(
            background, CAR, render.sd_box(xs, ys, bx, by, CAR_HALF[0] * s, CAR_HALF[1] * s, ux, -uy)
        )
        r = canvas.radius_px(2 * WHEEL_RADIUS)
        for side in (-0.6, 0.6):
            wx = x + ux * side * CAR_HALF[0] + nx * WHEEL_RADIUS
            wy = height(x) + uy * side * CAR_HALF[0] + ny * WHEEL_RADIUS
            img = render.paint(img, WHEEL, render.sd_circle(xs, ys, *canvas.to_px(wx, wy), r))
        return img
