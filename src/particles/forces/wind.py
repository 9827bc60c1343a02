"""``wind``: a push along the force's point taken as a vector, as in the original program
(kernels/forces/wind.cl).

    a = strength * point * F

F the falloff every point force has, d the distance from the particle to that point (for
the sphere shape). Wind has no potential.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff
from particles.forces.kind import POINT, ForceKind


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    v = np.asarray(force.position, dtype=np.float64)
    return v[None, :] * (force.strength * falloff(pos - v, force))[:, None]


def params(force) -> list[float]:
    return []


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    return {"falloff": Force("wind", strength=0.5, falloff=Falloff(1.0, 0.0, 2.5),
                             position=tuple(rng.uniform(-1, 1, 3)))}


KIND = ForceKind(
    name="wind",
    summary="a push along the force's point taken as a direction vector (the original's "
            "wind), weakened by a distance falloff",
    role=POINT,
    keys=keys.POINT_KEYS,
    source="forces/wind.cl",
    accel=accel,
    params=params,
    param_names=(),
    samples=samples,
)
