"""Cameras: where a particle lands on the image, how far it is, how big its disc is.

The render pipeline is camera, then projection, then rasteriser: ``kernels/project.cl``
writes, per particle, its screen position (column u, row v, pixel centres at integers,
row 0 at the top), its depth and its disc radius in pixels; the exact and the splat
rasterisers read only that. :meth:`Camera.project` is the same projection in NumPy
(float64), the reference the device projection and the renderers are tested against.

Today's view is the :class:`OrthographicCamera`: the paper's orthographic projection
onto xy, looking down -z with +y up, ``width`` scene units across the image around
``center``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from particles.runtime.defines import Define

#: Fraction of the scene's larger extent added as a margin on each side when framing.
FRAME_MARGIN = 0.1
#: Reals in the camera argument of kernels/project.cl (a real16; see camera.h).
CAMERA_REALS = 16


@dataclass(frozen=True)
class OrthographicCamera:
    """Orthographic onto xy: pixel (row r, column c) of a w x h image has its centre at
    ``x = cx + (c + 0.5 - w/2) * s``, ``y = cy - (r + 0.5 - h/2) * s``, ``s = width / w``.

    Depth is ``-z`` (larger z is nearer); a disc's radius is ``epsilon / s`` pixels."""

    center: tuple[float, float]
    width: float

    projection = "orthographic"

    def pixel_size(self, resolution: tuple[int, int]) -> float:
        return self.width / resolution[0]

    def defines(self) -> dict[str, Define]:
        return {"CAMERA_ORTHOGRAPHIC": True}

    def kernel_values(self, resolution: tuple[int, int], epsilon: float) -> np.ndarray:
        """The 16 numbers of project.cl's ``camera`` argument (float64; the caller casts).

        Orthographic: cx, cy, 1/s, u offset, v offset, radius in pixels (camera.h)."""
        w, h = resolution
        inv_s = 1.0 / self.pixel_size(resolution)
        out = np.zeros(CAMERA_REALS)
        out[:6] = (self.center[0], self.center[1], inv_s, w * 0.5 - 0.5, h * 0.5 - 0.5,
                   epsilon * inv_s)
        return out

    def project(self, pos: np.ndarray, resolution: tuple[int, int], epsilon: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Columns u, rows v, depths and radii in pixels of ``pos`` (n, 3 or more), float64."""
        p = np.asarray(pos, dtype=np.float64)
        w, h = resolution
        inv_s = 1.0 / self.pixel_size(resolution)
        with np.errstate(over="ignore", invalid="ignore"):
            u = (p[:, 0] - self.center[0]) * inv_s + (w * 0.5 - 0.5)
            v = -(p[:, 1] - self.center[1]) * inv_s + (h * 0.5 - 0.5)
        depth = -p[:, 2] if p.shape[1] > 2 else np.zeros(len(p))
        return u, v, depth, np.full(len(p), epsilon * inv_s)

    @classmethod
    def framing(cls, points: Sequence[tuple[float, float]], resolution: tuple[int, int],
                epsilon: float, center: tuple[float, float] | None = None,
                width: float | None = None) -> OrthographicCamera:
        """A view holding every point's disc with a margin; a given ``center`` or
        ``width`` is kept (the other is chosen so that the points still fit)."""
        pts = list(points) or [(0.0, 0.0), (1.0, 1.0)]
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        pad = FRAME_MARGIN * max(max(xs) - min(xs), max(ys) - min(ys)) + epsilon
        x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
        if center is None:
            center = ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
        if width is None:
            # Half-extents from the (possibly user-given) centre, so the padded box fits
            # even when the centre was moved; the height in scene units is width * h / w.
            half_w = max(center[0] - x0, x1 - center[0])
            half_h = max(center[1] - y0, y1 - center[1])
            w_px, h_px = resolution
            width = max(2.0 * half_w, 2.0 * half_h * w_px / h_px)
        return cls(center=(float(center[0]), float(center[1])), width=float(width))


#: The cameras a scene can have (only today's view so far).
Camera = OrthographicCamera
