"""Where on an emitter its particles are born: one table of shapes (:data:`SHAPES`).

The schema's list of shapes, the emitter's shape keys (which shape takes which, and
their defaults: checked by :class:`~particles.scene.model.Emitter`) and the sampling of
birth places (:mod:`particles.emitters`) all come from it, so a new shape is one entry.
Each sampler gives the newborns' offsets from the emitter's point at their birth times
``t``, uniform on the shape.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from particles.scene.curves import Curve
from particles.scene.limits import direction


def value_at(value, times: np.ndarray) -> np.ndarray:
    """A scene number at each birth time: a curve evaluated, a number broadcast."""
    if isinstance(value, Curve):
        return np.asarray(value(times), dtype=np.float64)
    return np.full(times.shape, float(value))


def vector_at(vector, times: np.ndarray) -> np.ndarray:
    return np.stack([value_at(c, times) for c in vector], axis=1)


def unit_rows(v: np.ndarray, fallback: tuple[float, float, float]) -> np.ndarray:
    """Rows of v normalised (:func:`~particles.scene.limits.direction`: no square under-
    or overflows); a zero row becomes ``fallback``."""
    unit = direction(v)
    return np.where(np.any(unit != 0, axis=1)[:, None], unit,
                    np.asarray(fallback, dtype=np.float64))


def basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors per row, perpendicular to the (unit) rows of ``normal`` and to
    each other: a frame for discs and cones (the x axis crossed in, or y where the
    normal is close to x)."""
    helper = np.where((np.abs(normal[:, 0]) < 0.9)[:, None], [[1.0, 0.0, 0.0]],
                      [[0.0, 1.0, 0.0]])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(normal, e1)


#: f(value of a shape key, t, the emitter's point at t, rng) -> (n, 3) offsets.
Sampler = Callable[[Callable[[str], Any], np.ndarray, np.ndarray, np.random.Generator],
                   np.ndarray]


@dataclass(frozen=True)
class EmitterShape:
    """One shape: the keys it takes (with their defaults; None: required) and how a
    newborn's place on it is drawn."""

    name: str
    keys: Mapping[str, Any] = field(default_factory=dict)
    sample: Sampler = field(default=lambda value, t, place, rng: np.zeros((len(t), 3)))


def _sphere(value, t, place, rng) -> np.ndarray:
    """Uniform in the ball's volume (radius r * cbrt(u)), or on its surface."""
    n = len(t)
    radius = value_at(value("radius"), t)
    along = unit_rows(rng.normal(size=(n, 3)), (0.0, 0.0, 1.0))
    r = radius if value("surface") else radius * np.cbrt(rng.random(n))
    return along * r[:, None]


def _box(value, t, place, rng) -> np.ndarray:
    return (rng.random((len(t), 3)) - 0.5) * vector_at(value("size"), t)


def _disc(value, t, place, rng) -> np.ndarray:
    """Uniform over the disc's area (radius r * sqrt(u)), in the plane of its normal."""
    n = len(t)
    radius = value_at(value("radius"), t)
    normal = unit_rows(vector_at(value("normal"), t), (0.0, 0.0, 1.0))
    e1, e2 = basis(normal)
    r = radius * np.sqrt(rng.random(n))
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    return e1 * (r * np.cos(phi))[:, None] + e2 * (r * np.sin(phi))[:, None]


def _line(value, t, place, rng) -> np.ndarray:
    """Uniform along the segment from the emitter's point to ``end``."""
    return (vector_at(value("end"), t) - place) * rng.random(len(t))[:, None]


SHAPES: Mapping[str, EmitterShape] = MappingProxyType({s.name: s for s in (
    EmitterShape("point"),
    EmitterShape("sphere", {"radius": 1.0, "surface": False}, _sphere),
    EmitterShape("box", {"size": (1.0, 1.0, 1.0)}, _box),
    EmitterShape("disc", {"radius": 1.0, "normal": (0.0, 0.0, 1.0)}, _disc),
    EmitterShape("line", {"end": None}, _line),
)})


def shape_keys() -> dict[str, tuple[str, ...]]:
    """Each shape key and the shapes that take it."""
    out: dict[str, tuple[str, ...]] = {}
    for shape in SHAPES.values():
        for key in shape.keys:
            out[key] = (*out.get(key, ()), shape.name)
    return out


def shape_defaults() -> dict[str, Any]:
    """The shape keys' values when absent (a required key has none)."""
    return {key: default for shape in SHAPES.values() for key, default in shape.keys.items()
            if default is not None}
