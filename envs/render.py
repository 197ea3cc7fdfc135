"""A signed-distance rasteriser that runs under `jit` and `vmap`.

Shapes are evaluated as signed distances in pixel units over a constant grid of pixel
centres; `coverage(d) = clip(0.5 - d, 0, 1)` turns a distance into a 1-pixel anti-aliased
alpha, so a sub-pixel move of a shape still changes the image. Layers are composited with
the "over" blend on a float32 grayscale canvas in [0, 1] and stored as uint8.

World geometry is mapped to pixels by a `Canvas`, an affine map with one scale for both
axes (world y points up, pixel rows point down). Widths are given in world units and kept
at least `MIN_WIDTH_PX` wide so thin parts never vanish at small image sizes.

All functions broadcast: `xs` is float32[1, W] and `ys` float32[H, 1], so a distance is
float32[H, W]; under `vmap` the shape parameters gain a batch axis and nothing else changes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

MIN_WIDTH_PX = 1.5


class Canvas(NamedTuple):
    """A square image of `size` pixels looking at the world box centred on `center`.

    `half_extent` is half the side of the world square shown, in world units.
    """

    size: int
    center: tuple[float, float]
    half_extent: float

    @property
    def scale(self) -> float:
        """Pixels per world unit."""
        return self.size / (2.0 * self.half_extent)

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre coordinates: xs float32[1, W], ys float32[H, 1]."""
        c = np.arange(self.size, dtype=np.float32) + 0.5
        return c[None, :], c[:, None]

    def to_px(self, x, y):
        """World point (x, y) -> pixel coordinates (column, row), float32."""
        cx, cy = self.center
        s = self.scale
        return (x - cx) * s + 0.5 * self.size, (cy - y) * s + 0.5 * self.size

    def radius_px(self, width: float) -> float:
        """Half of a world-unit width in pixels, never below MIN_WIDTH_PX / 2."""
        return max(0.5 * width * self.scale, 0.5 * MIN_WIDTH_PX)


def sd_circle(xs, ys, cx, cy, r):
    """Signed distance to a disc of centre (cx, cy) and radius r (pixels) -> float32[H, W]."""
    return jnp.sqrt((xs - cx) ** 2 + (ys - cy) ** 2) - r


def sd_capsule(xs, ys, ax, ay, bx, by, r):
    """Signed distance to the segment a-b thickened by r (pixels) -> float32[H, W]."""
    bax, bay = bx - ax, by - ay
    inv_len2 = 1.0 / jnp.maximum(bax * bax + bay * bay, 1e-12)
    pax, pay = xs - ax, ys - ay
    h = jnp.clip((pax * bax + pay * bay) * inv_len2, 0.0, 1.0)
    dx, dy = pax - bax * h, pay - bay * h
    return jnp.sqrt(dx * dx + dy * dy) - r


def sd_box(xs, ys, cx, cy, hw, hh, ux=None, uy=None):
    """Signed distance to a box of half sizes (hw, hh) centred on (cx, cy) -> float32[H, W].

    (ux, uy) is the unit vector of the box's width axis in pixel coordinates; leave it
    out for an axis-aligned box (cheaper: no rotation per pixel).
    """
    px, py = xs - cx, ys - cy
    if ux is not None:
        px, py = px * ux + py * uy, py * ux - px * uy
    qx = jnp.abs(px) - hw
    qy = jnp.abs(py) - hh
    outside = jnp.sqrt(jnp.maximum(qx, 0.0) ** 2 + jnp.maximum(qy, 0.0) ** 2)
    return outside + jnp.minimum(jnp.maximum(qx, qy), 0.0)


def rect_coverage(xs, ys, cx, cy, hw, hh):
    """Exact pixel-area coverage of an axis-aligned box, half sizes (hw, hh) >= 0.5 px.

    Separable: a product of a per-column and a per-row coverage, so far cheaper per pixel
    than a box SDF.  -> float32[H, W] in [0, 1]
    """
    return coverage(jnp.abs(xs - cx) - hw) * coverage(jnp.abs(ys - cy) - hh)


def coverage(d):
    """Anti-aliased alpha in [0, 1] from a signed distance in pixels."""
    return jnp.clip(0.5 - d, 0.0, 1.0)


def over(dst, value, alpha):
    """Composite a layer of grey `value` with `alpha` over `dst` (all broadcastable)."""
    return dst + (value - dst) * alpha


def to_uint8(img):
    """float32 [0, 1] image -> uint8, rounded."""
    return (jnp.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(jnp.uint8)


def paint(dst, value, d):
    """Composite a shape of grey `value` and signed distance `d` (pixels) over `dst`."""
    return over(dst, value, coverage(d))
