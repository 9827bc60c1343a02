"""Cameras: where a particle lands on the image, how far it is, how big its disc is.

The render pipeline is camera, then projection, then rasteriser: ``kernels/project.cl``
writes, per particle, its screen position (column u, row v, pixel centres at integers,
row 0 at the top), its depth and its disc radius in pixels; the rasterisers read only
that. :meth:`Camera.project` is the same projection in NumPy (float64), the reference the
device projection and the renderers are tested against.

A camera sits at ``position`` with an orthonormal frame: forward f = normalise(lookAt -
position), right r = normalise(f x up), up u = r x f. A point q at d = q - position has
camera coordinates x_c = d.r, y_c = d.u and depth z_c = d.f. With the image w x h pixels:

- ``perspective`` (a pinhole, vertical field of view ``fov``, t = tan(fov / 2), aspect =
  w / h): column = (x_c / (z_c t aspect) + 1) / 2 w - 1/2, row = (1 - y_c / (z_c t)) / 2
  h - 1/2; a disc of radius epsilon (scene units) is epsilon / (z_c t) h / 2 pixels;
  particles nearer than epsilon in front of the camera, or behind it, are not drawn;
- ``orthographic`` (``width`` scene units across): column = x_c w / width + (w - 1) / 2,
  row = -y_c w / width + (h - 1) / 2; every disc epsilon w / width pixels.

The original's view (``render.center`` and ``width``) is the orthographic camera at
(cx, cy, 0) looking down -z with +y up: x_c = x - cx, y_c = y - cy, depth -z.

Depth of field (a perspective camera with ``fStop`` N and ``focusDistance`` s): the
pinhole becomes a thin lens. Its focal length f follows from the field of view by the
full-frame convention: a film 36 mm wide spans the image's width, with one scene unit
read as one metre, so the film is 0.036 scene units wide and f = 0.036 F / w scene
units, F = h / (2 t) the pixels per unit of x_c / z_c. The aperture is A = f / N, and a
point at depth z is imaged as a blur circle of diameter c = A |z - s| / z f / (s - f) on
the film, c_px = c w / 0.036 = F f / (N (s - f)) |z - s| / z pixels. Each disc is then
drawn with radius sqrt(r^2 + (c_px / 2)^2), r the pinhole radius: the disc convolved
with the blur circle has the second moment of a disc of that radius (second moments of
independent spreads add: a uniform disc of radius a has mean squared radius a^2 / 2), and
the radius stays r, with a continuous slope, as c_px goes to 0, where r + c_px / 2
would widen a barely defocused disc by a kink. The particle's light is kept: both modes'
profiles are scaled shapes of the disc (cloudy a constant, smooth a cone of peak
exposure epsilon), so their integral is proportional to the radius squared, and each hit
is weighted by (r / r_new)^2. A particle at the focus (c = 0) keeps radius r and weight
1 exactly. s must exceed f (nearer, a thin lens focuses nothing).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from particles.runtime.defines import Define

#: Fraction of the scene's larger extent added as a margin on each side when framing.
FRAME_MARGIN = 0.1
#: Reals in the camera argument of kernels/project.cl (a real16; see camera.h).
CAMERA_REALS = 16
#: The film width of the depth-of-field lens, in scene units: 36 mm (full frame) with
#: one scene unit read as one metre (see the module docstring).
FILM_WIDTH = 0.036


def _unit(v: np.ndarray) -> np.ndarray:
    from particles.scene.limits import direction

    return direction(v)


@dataclass(frozen=True)
class Camera:
    """A camera at one instant (see the module docstring): its projection, position,
    unit frame (right, up, forward) and ``fov`` (degrees, perspective) or ``width``
    (scene units, orthographic)."""

    projection: str
    position: tuple[float, float, float]
    right: tuple[float, float, float]
    up: tuple[float, float, float]
    forward: tuple[float, float, float]
    fov: float | None = None
    width: float | None = None
    #: Distance to the point looked at: where :meth:`pixel_size` is measured.
    focus: float = 1.0
    #: The original's view onto xy (CAMERA_XY: x_c = x - cx, y_c = y - cy, depth -z,
    #: computed without the frame, so that z alone never spoils x and y).
    xy: bool = False
    #: The thin lens's f-number and focus distance (both or neither; perspective only).
    f_stop: float | None = None
    focus_distance: float | None = None

    @classmethod
    def looking(cls, projection: str, position, look_at, up, fov: float | None = None,
                width: float | None = None, f_stop: float | None = None,
                focus_distance: float | None = None) -> Camera:
        p = np.asarray(position, dtype=np.float64)
        f = np.asarray(look_at, dtype=np.float64) - p
        focus = float(np.linalg.norm(f))
        f = _unit(f)
        r = _unit(np.cross(f, np.asarray(up, dtype=np.float64)))
        u = np.cross(r, f)
        return cls(projection, tuple(p), tuple(r), tuple(u), tuple(f), fov, width,
                   focus if focus > 0 else 1.0, f_stop=f_stop, focus_distance=focus_distance)

    @property
    def perspective(self) -> bool:
        return self.projection == "perspective"

    def pixel_size(self, resolution: tuple[int, int]) -> float:
        """Scene units per pixel (at the focus distance for a perspective camera)."""
        w, h = resolution
        if self.perspective:
            return 2.0 * self.focus * math.tan(math.radians(self.fov) / 2.0) / h
        return self.width / w

    @property
    def depth_of_field(self) -> bool:
        return self.perspective and self.f_stop is not None and self.focus_distance is not None

    def defines(self) -> dict[str, Define]:
        if self.perspective:
            if self.depth_of_field:
                return {"CAMERA_PERSPECTIVE": True, "DEPTH_OF_FIELD": True}
            return {"CAMERA_PERSPECTIVE": True}
        return {"CAMERA_ORTHOGRAPHIC": True, **({"CAMERA_XY": True} if self.xy else {})}

    def _focal(self, resolution: tuple[int, int]) -> float:
        """Pixels per unit of x_c / z_c (perspective) or of x_c (orthographic)."""
        w, h = resolution
        if self.perspective:
            return h / (2.0 * math.tan(math.radians(self.fov) / 2.0))
        return w / self.width

    def focal_length(self, resolution: tuple[int, int]) -> float:
        """The thin lens's focal length in scene units: 0.036 F / w (FILM_WIDTH)."""
        return FILM_WIDTH * self._focal(resolution) / resolution[0]

    def lens_values(self, resolution: tuple[int, int]) -> np.ndarray:
        """project.cl's ``lens`` argument (DEPTH_OF_FIELD): the focus distance s and the
        blur circle's radius in pixels per unit of |z - s| / z, F f / (2 N (s - f))."""
        from particles.scene.validation import bound, scene_error

        s, n = float(self.focus_distance), float(self.f_stop)
        f = self.focal_length(resolution)
        if not s > f:
            # A curve may pass under f where the loader could not check it.
            raise scene_error(None, ("render", "camera", "focusDistance"), "the focus is "
                              f"nearer than the lens's focal length ({bound(f)} scene units)",
                              value=s, expected=f"a distance > {bound(f)}")
        return np.array([s, self._focal(resolution) * f / (2.0 * n * (s - f))])

    def defocus(self, depth: np.ndarray, radius: np.ndarray, resolution: tuple[int, int]
                ) -> tuple[np.ndarray, np.ndarray]:
        """The drawn radii and light weights of discs of pinhole ``radius`` (pixels) at
        ``depth`` (float64; see the module docstring): the radius and 1 unchanged
        without depth of field, or where a disc is not drawn."""
        radius = np.asarray(radius, np.float64)
        if not self.depth_of_field:
            return radius, np.ones_like(radius)
        s, k = self.lens_values(resolution)
        drawn = radius > 0
        z = np.where(drawn, np.asarray(depth, np.float64), 1.0)
        half = k * np.abs(z - s) / z
        wide = np.where(drawn, np.sqrt(radius**2 + half**2), radius)
        with np.errstate(divide="ignore", invalid="ignore"):
            light = np.where(drawn, (radius / np.where(drawn, wide, 1.0)) ** 2, 1.0)
        return wide, light

    def kernel_values(self, resolution: tuple[int, int], epsilon: float) -> np.ndarray:
        """The 16 numbers of project.cl's ``camera`` argument (float64; the caller casts):
        position, right, up, forward, pixels per unit, the two pixel offsets, and the disc
        radius (in pixels, orthographic; times the depth, perspective)."""
        w, h = resolution
        focal = self._focal(resolution)
        out = np.zeros(CAMERA_REALS)
        out[0:3], out[3:6], out[6:9], out[9:12] = (self.position, self.right, self.up,
                                                   self.forward)
        out[12:16] = (focal, (w - 1) * 0.5, (h - 1) * 0.5, epsilon * focal)
        return out

    def project(self, pos: np.ndarray, resolution: tuple[int, int], epsilon: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Columns u, rows v, depths and disc radii in pixels of ``pos`` (n, 3), float64;
        radius 0 for a particle the camera does not draw (behind it, or nearer than
        epsilon)."""
        p = np.asarray(pos, dtype=np.float64)[:, :3]
        if p.shape[1] < 3:
            p = np.pad(p, ((0, 0), (0, 3 - p.shape[1])))
        w, h = resolution
        focal = self._focal(resolution)
        d = p - np.asarray(self.position)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if self.xy:
                xc, yc, zc = d[:, 0], d[:, 1], -d[:, 2]
            else:
                xc, yc, zc = (d @ np.asarray(self.right), d @ np.asarray(self.up),
                              d @ np.asarray(self.forward))
            if self.perspective:
                seen = zc > epsilon
                safe = np.where(seen, zc, 1.0)
                u = xc / safe * focal + (w - 1) * 0.5
                v = -yc / safe * focal + (h - 1) * 0.5
                radius = np.where(seen, epsilon * focal / safe, 0.0)
            else:
                u = xc * focal + (w - 1) * 0.5
                v = -yc * focal + (h - 1) * 0.5
                radius = np.full(len(p), epsilon * focal)
        return u, v, zc, radius


def original_view(center: Sequence[float], width: float) -> Camera:
    """The original's view: orthographic at (cx, cy, 0) looking down -z, +y up."""
    return Camera("orthographic", (float(center[0]), float(center[1]), 0.0), (1.0, 0.0, 0.0),
                  (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), None, float(width), 1.0, xy=True)


def camera_at(settings, frame: float) -> Camera:
    """The camera of a scene's ``render`` settings at ``frame`` (curves evaluated)."""
    spec = settings.camera
    if spec is None:
        return original_view(settings.center, settings.width)
    from particles.scene.curves import evaluated

    s = evaluated(spec, frame)
    lens = s.projection == "perspective" and s.f_stop is not None \
        and s.focus_distance is not None
    return Camera.looking(s.projection, s.position, s.look_at, s.up,
                          fov=float(s.field_of_view) if s.projection == "perspective" else None,
                          width=float(s.width) if s.width is not None else None,
                          f_stop=float(s.f_stop) if lens else None,
                          focus_distance=float(s.focus_distance) if lens else None)


@dataclass(frozen=True)
class OrthographicCamera:
    """The original's view as the loader frames it: ``width`` scene units across the
    image around ``center``, looking down -z (see :func:`original_view`)."""

    center: tuple[float, float]
    width: float

    projection = "orthographic"

    @property
    def camera(self) -> Camera:
        return original_view(self.center, self.width)

    def pixel_size(self, resolution: tuple[int, int]) -> float:
        return self.width / resolution[0]

    def defines(self) -> dict[str, Define]:
        return self.camera.defines()

    def kernel_values(self, resolution: tuple[int, int], epsilon: float) -> np.ndarray:
        return self.camera.kernel_values(resolution, epsilon)

    def project(self, pos, resolution, epsilon):
        return self.camera.project(pos, resolution, epsilon)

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
