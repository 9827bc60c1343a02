"""The limits of the engine's fixed-size types, in one place, checked when a scene is built.

A scene's numbers reach the kernels as the scene's precision (``float32`` unless
``integration.precision`` is ``float64``) and its frames as 32-bit integers. A value the
JSON Schema accepts can still be beyond what those types hold: a ``mass`` of 1e308 in a
float32 scene becomes infinity on the device, a ``strength`` of 1e-50 becomes 0, a
lifetime of 1e12 frames wraps around. :func:`check_system` refuses every such value at
its JSON path, with the limit, before anything runs:

- every number of a force, an emitter, an explicit particle, the timestep and the view:
  a magnitude at most the precision's largest (3.4e38 for float32), and either 0 or at
  least its smallest normal number (1.2e-38; GPUs flush smaller ones to 0);
- the timestep's square too (the integrators multiply accelerations by dt^2);
- lifetimes (with their noise) and burst frames: at most :data:`MAX_FRAMES` frames.

Curves are checked at their keys' values.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

#: The most frames a lifetime or a run may span: death frames are int32 on the device,
#: with room for the frame counter itself.
MAX_FRAMES = 2**31 - 2**20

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
    render = system.render
    for key in ("epsilon", "width"):
        check_number(float(getattr(render, key)), ("render", key), precision)
    for k, c in enumerate(render.center):
        check_number(float(c), ("render", "center", k), precision)
    if render.camera is not None:
        for path, v in _numbers(render.camera, ("render", "camera")):
            check_number(v, path, precision)
