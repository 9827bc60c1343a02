"""The limits of the engine's fixed-size types, in one place, checked when a scene is built.

A scene's numbers reach the kernels as the scene's precision (``float32`` unless
``integration.precision`` is ``float64``) and its frames as 32-bit integers. A value the
JSON Schema accepts can still be beyond what those types hold: a ``mass`` of 1e308 in a
float32 scene becomes infinity on the device, a ``strength`` of 1e-50 becomes 0, a
lifetime of 1e12 frames wraps around. :func:`check_system` refuses every such value at
its JSON path, with the limit, before anything runs:

- every number of a force, an emitter, a collider, an explicit particle, the timestep
  and the render settings (view, camera, colour ramp, fade): a magnitude at most the precision's
  largest (3.4e38 for float32), and either 0 or at least its smallest normal number
  (1.2e-38; GPUs flush smaller ones to 0);
- the timestep's square too (the integrators multiply accelerations by dt^2);
- lifetimes (with their noise) and burst frames: at most :data:`MAX_FRAMES` frames;
- counts: particles (``initialParticles.count``, a burst's ``count``) at most
  :data:`MAX_PARTICLES`, ``substeps`` at most :data:`MAX_SUBSTEPS`;
- the image: a disc at most :data:`MAX_DISC_PIXELS` in radius, the colour ramp's range
  one whose reciprocal the kernels hold, and one particle's light (``exposure`` times the
  mode's peak, :func:`light_range`) such that no pixel of a frame can be NaN, infinite
  or flushed to 0, in either precision (frames are float32 always).

Curves are checked at their keys' values. Frame and step counts given to the API are
checked by :func:`whole_count` (Python integers, so that a NumPy integer cannot wrap).
"""

from __future__ import annotations

import dataclasses
import math
import operator
from collections.abc import Iterator
from typing import Any

import numpy as np

from particles.errors import SceneError

#: The most frames a lifetime or a run may span: death frames are int32 on the device,
#: with room for the frame counter itself.
MAX_FRAMES = 2**31 - 2**20
#: The most particles a scene may hold at once (initial, born in one burst, or slots in
#: use): slot indices and counts are 32-bit on the device (uint, with int32 arithmetic
#: in places), and the exact renderer's 64-bit fixed-point pixel sums hold 2^33
#: full-weight hits, so that every particle on one pixel still fits.
MAX_PARTICLES = 2**31 - 1
#: The most integration steps a frame may take. Each substep is at least one kernel
#: launch and the host's work around it: 180 us (verlet) to 1 ms (rk4) for 4 particles
#: on the 2-core PoCL host, tens of us on a GPU. 65,536 substeps is then 12 s to a
#: minute for one frame of an empty scene: a run that still ends. A scene that needs
#: more wants a shorter timestep per frame, or more frames (3.5e38 substeps, which the
#: schema's integer allows, would never end).
MAX_SUBSTEPS = 2**16
#: The largest disc radius in pixels (epsilon over the pixel size at the view's focus).
#: Images are at most 16,384 pixels across, so a disc 1,024 times wider already covers
#: every pixel alike; past it the renderers' integer pixel arithmetic (the splat's grid
#: step, 2^24 being where float32 stops counting whole pixels) would overflow.
MAX_DISC_PIXELS = 2**24
#: Frames are float32 (an EXR stores them as they are), whatever the precision.
_FRAME_MAX = float(np.finfo(np.float32).max)
_FRAME_TINY = float(np.finfo(np.float32).tiny)
#: The exact renderer's fixed-point unit of a full-weight hit (kernels/render.cl): it
#: scales its sums by light / 2^30, which must stay a normal float32.
_FIXED_ONE = 2.0**30

#: The kernels' real type for each precision.
REAL = {"float32": np.float32, "float64": np.float64}

JsonPath = tuple[str | int, ...]


def limits(precision: str) -> tuple[float, float]:
    """(largest magnitude, smallest nonzero magnitude) a number of ``precision`` holds."""
    info = np.finfo(REAL[precision])
    return float(info.max), float(info.tiny)


def _values(value: Any) -> Iterator[float]:
    from particles.scene.curves import Curve

    if isinstance(value, Curve):
        lo, hi = value.value_range
        yield lo
        yield hi
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield float(value)


def _camel(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(w.capitalize() for w in rest)


def _numbers(obj: Any, path: JsonPath, names: dict[str, str] | None = None
             ) -> Iterator[tuple[JsonPath, float]]:
    """Every number of a scene object (dataclass, tuple, number or curve) with its path."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            if f.name in ("kind", "source"):
                continue
            key = (names or {}).get(f.name, _camel(f.name))
            yield from _numbers(getattr(obj, f.name), (*path, key))
    elif isinstance(obj, tuple):
        for i, item in enumerate(obj):
            yield from _numbers(item, (*path, i))
    else:
        for v in _values(obj):
            yield path, v


def _problem(path: JsonPath, value: float, precision: str, expected: str):
    from particles.scene.validation import scene_error

    hint = "" if precision == "float64" else ', or "integration": {"precision": "float64"}'
    return scene_error(None, path, f"out of range for {precision} kernels", value=value,
                       expected=expected + hint)


def _frames_problem(path: JsonPath, value: float, expected: str):
    from particles.scene.validation import scene_error

    return scene_error(None, path, "more frames than the engine counts (32-bit frame "
                       "numbers)", value=value, expected=expected)


def check_number(value: float, path: JsonPath, precision: str) -> None:
    """Refuse a number ``precision`` cannot hold (see the module docstring)."""
    largest, tiny = limits(precision)
    if not math.isfinite(value) or abs(value) > largest:
        raise _problem(path, value, precision, f"a magnitude at most {largest:.3g}")
    if value != 0 and abs(value) < tiny:
        raise _problem(path, value, precision, f"0 or a magnitude at least {tiny:.3g}")


def _count_problem(path: JsonPath, value: float, what: str, most: int, why: str):
    from particles.scene.validation import scene_error

    return scene_error(None, path, f"more {what} than the engine {why}", value=value,
                       expected=f"at most {most:,}")


def whole_count(value: Any, what: str, least: int = 0, most: int = MAX_FRAMES) -> int:
    """``value`` (a frame or step count given to the API) as a Python int from ``least``
    to ``most``: a TypeError unless it is a whole number (``operator.index``: Python and
    NumPy integers, not bools or floats), a :class:`~particles.errors.SceneError` (a
    ValueError) out of range. Checked as a Python int, so that a NumPy int32 cannot
    wrap around in the arithmetic that follows."""

    if isinstance(value, bool):
        raise TypeError(f"{what} takes a whole number, not {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise TypeError(f"{what} takes a whole number, not {value!r}") from None
    if not least <= number <= most:
        raise SceneError(f"{what}: got {number}; expected a whole number from {least:,} to "
                         f"{most:,} (frame numbers are 32-bit on the device).", value=number,
                         expected=f"from {least} to {most}")
    return number


def frames_from(start: int, value: Any, what: str) -> int:
    """``value`` frames more after frame ``start`` (:func:`whole_count`), refused where
    they would pass :data:`MAX_FRAMES`."""

    frames = whole_count(value, what, 0, MAX_FRAMES)
    if start + frames > MAX_FRAMES:
        raise SceneError(f"{what}: {frames} frames from frame {start} would pass frame "
                         f"{MAX_FRAMES:,}, the most the engine counts (32-bit frame "
                         f"numbers).", value=frames,
                         expected=f"at most {MAX_FRAMES - start} frames")
    return frames


def direction(vectors: Any) -> np.ndarray:
    """``vectors`` (one, or rows) scaled to length 1 in float64, each divided by its
    largest component first, so that the squares of the norm neither underflow (a
    float64 axis of 1e-300 has a direction) nor overflow; a zero vector stays zero."""
    v = np.asarray(vectors, dtype=np.float64)
    scale = np.max(np.abs(v), axis=-1, keepdims=True)
    safe = np.where(scale > 0, scale, 1.0)
    scaled = v / safe
    length = np.linalg.norm(scaled, axis=-1, keepdims=True)
    return np.where(scale > 0, scaled / np.where(length > 0, length, 1.0), 0.0)


def light_range() -> tuple[float, float]:
    """The (least, most) one particle's light may be: ``exposure`` times the mode's peak
    (``epsilon`` for smooth discs, 1 for cloudy ones and the preview), what a lone
    particle adds to the pixel under its centre.

    At most float32's largest over :data:`MAX_PARTICLES`, so that every particle on one
    pixel still sums to a finite float32 (1.6e29); at least float32's smallest normal
    number times the exact renderer's fixed-point unit 2^30, so that the scale it applies
    (light / 2^30) is not flushed to 0 and a lone particle is not lost (1.3e-29)."""
    return _FRAME_TINY * _FIXED_ONE, _FRAME_MAX / MAX_PARTICLES


def check_render(render, precision: str = "float32") -> None:
    """The render settings' limits (the module docstring): a SceneError at the first
    value beyond one. Part of :func:`check_system`; the renderer checks settings it is
    given directly too."""
    from particles.scene.modes import MODES

    for key in ("epsilon", "width"):
        check_number(float(getattr(render, key)), ("render", key), precision)
    for k, c in enumerate(render.center):
        check_number(float(c), ("render", "center", k), precision)
    if render.camera is not None:
        for path, v in _numbers(render.camera, ("render", "camera")):
            check_number(v, path, precision)
    if render.color is not None:
        for path, v in _numbers(render.color, ("render", "color")):
            check_number(v, path, precision)
        if render.color.range is not None:
            lo, hi = render.color.range
            # The tint pass multiplies by 1 / (hi - lo): a normal number of the precision
            # too, or a particle at lo would weigh 0 * inf (NaN).
            largest, tiny = limits(precision)
            span = abs(float(hi) - float(lo))
            if not (math.isfinite(span) and tiny <= 1.0 / span <= largest):
                from particles.scene.validation import scene_error

                raise scene_error(None, ("render", "color", "range"), f"a range {precision} "
                                  f"kernels cannot divide by", value=[lo, hi],
                                  expected=f"ends from {1 / largest:.3g} to {1 / tiny:.3g} "
                                           f"apart")
    if render.fade is not None:
        check_number(float(render.fade.fade_in), ("render", "fade", "in"), precision)
        check_number(float(render.fade.fade_out), ("render", "fade", "out"), precision)
    pixel = float(render.pixel_size)
    radius = float(render.epsilon) / pixel if pixel > 0 else math.inf
    if not radius <= MAX_DISC_PIXELS:
        from particles.scene.validation import scene_error

        raise scene_error(None, ("render", "epsilon"), "a disc wider than the renderers "
                          "draw", value=render.epsilon,
                          expected=f"a disc radius of at most {MAX_DISC_PIXELS:,} pixels "
                                   f"(epsilon at most {MAX_DISC_PIXELS * pixel:.3g} with "
                                   f"this view and resolution; it is {radius:.3g} pixels)")
    _check_light(render, MODES[render.mode].peak(float(render.epsilon)), precision)


def _check_light(render, peak: float, precision: str) -> None:
    """One particle's light in :func:`light_range` (an ``"auto"`` exposure at 1, the
    exposure its pre-roll renders at; a curve at its lowest and highest keys, whose
    ratio scales a frame's image and must be a normal float32 too)."""
    from particles.scene.validation import scene_error

    least, most = light_range()
    exposure = render.exposure
    if isinstance(exposure, str):
        lo = hi = 1.0
    else:
        values = list(_values(exposure))
        lo, hi = min(values), max(values)
    for value in (lo, hi):
        if not least <= value * peak <= most:
            words = "epsilon (a smooth disc's peak)" if peak != 1.0 else "1"
            raise scene_error(
                None, ("render", "exposure"), "more light than float32 frames hold"
                if value * peak > most else "less light than float32 frames resolve",
                value=value, expected=f"exposure x {words} from {least:.2g} to {most:.2g}, "
                f"so that no pixel is infinite or lost with up to {MAX_PARTICLES:,} "
                f"particles on it: here an exposure from {least / peak:.3g} to "
                f"{most / peak:.3g}")
    if hi > 0 and lo / hi < _FRAME_TINY:
        raise scene_error(None, ("render", "exposure"), "keys too far apart for float32 "
                          "frames", value=lo, expected=f"keys within a factor "
                          f"{1 / _FRAME_TINY:.2g} of the largest ({hi:.3g})")


def _force_names(force) -> dict[str, str]:
    return {k.attr: k.json for k in force.kind.keys}


def check_system(system) -> None:
    """Every limit of the module docstring on a built scene (a SceneError at the first
    value beyond one)."""
    precision = system.integration.precision
    for i, force in enumerate(system.forces):
        for key in force.kind.keys:
            for path, v in _numbers(getattr(force, key.attr), ("forces", i, key.json)):
                if path[3:4] == ("particle",) or key.json == "particle":
                    if isinstance(path[-1], int):
                        path = (*path[:-1], "xyz"[path[-1]])
                check_number(v, path, precision)
    for i, emitter in enumerate(system.emitters):
        for path, v in _numbers(emitter, ("emitters", i), {"position": "particle",
                                                           "color": "color"}):
            if path[-2:-1] == ("particle",) and isinstance(path[-1], int):
                path = (*path[:-1], "xyz"[path[-1]])
            check_number(v, path, precision)
        span = max((abs(v) for v in _values(emitter.lifetime)), default=0.0) + max(
            (abs(v) for v in _values(emitter.lifetime_noise)), default=0.0)
        if span > MAX_FRAMES:
            raise _frames_problem(("emitters", i, "lifetime"), span,
                                  f"a lifetime (with its noise) of at most {MAX_FRAMES:,} "
                                  f"frames, or -1 for forever")
        for k, (frame, _) in enumerate(emitter.bursts):
            if frame > MAX_FRAMES:
                raise _frames_problem(("emitters", i, "bursts", k), frame,
                                      f"a frame at most {MAX_FRAMES:,}")
    initial = system.initial_particles
    if initial.particles:
        pos = np.array([p.position for p in initial.particles], dtype=np.float64)
        vel = np.array([p.velocity for p in initial.particles], dtype=np.float64)
        mass = np.array([p.mass for p in initial.particles], dtype=np.float64)
        for key, arr in (("position", pos), ("velocity", vel), ("mass", mass)):
            largest, tiny = limits(precision)
            bad = (np.abs(arr) > largest) | ((arr != 0) & (np.abs(arr) < tiny))
            if bad.any():
                index = np.argwhere(bad)[0]
                path = ("initialParticles", "particles", int(index[0]), key)
                if arr.ndim == 2:
                    path = (*path, int(index[1]))
                check_number(float(arr[tuple(index)]), path, precision)
    else:
        for path, v in _numbers(initial, ("initialParticles",),
                                {"box_min": "box", "box_max": "box"}):
            check_number(v, path, precision)
    dt = float(system.integration.timestep)
    check_number(dt, ("integration", "timestep"), precision)
    with np.errstate(over="ignore", under="ignore"):
        square = float(REAL[precision](dt) * REAL[precision](dt))
    if not math.isfinite(square) or square == 0.0:
        raise _problem(("integration", "timestep"), dt, precision,
                       "a timestep whose square the kernels can hold")
    for i, collider in enumerate(system.colliders):
        for path, v in _numbers(collider, ("colliders", i)):
            check_number(v, path, precision)
    _check_counts(system)
    check_render(system.render, precision)


def _check_counts(system) -> None:
    initial = system.initial_particles
    if initial.total > MAX_PARTICLES:
        path = ("initialParticles", "count") if initial.count else (
            "initialParticles", "particles")
        raise _count_problem(path, initial.total, "particles", MAX_PARTICLES,
                             "holds (32-bit counts)")
    for i, emitter in enumerate(system.emitters):
        for k, (_, count) in enumerate(emitter.bursts):
            if count > MAX_PARTICLES:
                raise _count_problem(("emitters", i, "bursts", k, "count"), count,
                                     "particles", MAX_PARTICLES, "holds (32-bit counts)")
    substeps = system.integration.substeps
    if substeps > MAX_SUBSTEPS:
        raise _count_problem(("integration", "substeps"), substeps, "substeps a frame",
                             MAX_SUBSTEPS, "finishes (each is at least a kernel launch)")
