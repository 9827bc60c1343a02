"""``vortex``: a swirl around the axis through the force's point (kernels/forces/vortex.cl).

    r_perp = r - (r . a) a,   a = strength * (a x r_perp) / |r_perp| * F

r = p - c, a the unit ``axis``, F the falloff every point force has; zero on the axis
itself (|r_perp| = 0, or within rounding of it: 8 epsilon of |r|). The swirl is
counter-clockwise seen from the tip of the axis for a positive strength. No potential
(its curl is not zero).
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff, unit_axis
from particles.forces.kind import POINT, ForceKind


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    a = unit_axis(force)
    perp = r - (r @ a)[:, None] * a
    length = np.sqrt((perp * perp).sum(axis=1))
    # On the axis r_perp is rounding: below 8 epsilon of |r| it counts as 0 (as the kernel).
    length = np.where(length > 8 * np.finfo(np.float64).eps * np.linalg.norm(r, axis=1),
                      length, 0.0)
    safe = np.where(length > 0, length, 1.0)
    scale = np.where(length > 0, force.strength * falloff(r, force) / safe, 0.0)
    return np.cross(a, perp) * scale[:, None]


def params(force) -> list[float]:
    return []


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    def point():
        return tuple(rng.uniform(-1, 1, 3))

    return {
        "z-axis": Force("vortex", strength=rng.uniform(0.5, 2), position=point()),
        "tilted-tube": Force("vortex", axis=tuple(rng.normal(size=3)), position=point(),
                             falloff=Falloff(1.0, 0.05, 1.5, "tube")),
    }


KIND = ForceKind(
    name="vortex",
    summary="a swirl around the axis through the force's point",
    role=POINT,
    keys=keys.POINT_KEYS,
    source="forces/vortex.cl",
    accel=accel,
    params=params,
    param_names=(),
    has_place=True,
    samples=samples,
)
