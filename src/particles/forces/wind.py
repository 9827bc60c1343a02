"""``wind``: a push along the force's point taken as a vector, as in the original program
(kernels/forces/wind.cl).

    a = strength * point / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]

d the distance from the particle to that point. Wind has no potential.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces.kind import POINT, ForceKind


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    v = np.asarray(force.position, dtype=np.float64)
    d = np.sqrt(((v - pos) ** 2).sum(axis=1))
    fall = force.falloff
    scale = force.strength / (d + 1.0) ** fall.strength
    inside = (d >= fall.min) & (d <= fall.max)
    return v[None, :] * np.where(inside, scale, 0.0)[:, None]


def params(force) -> list[float]:
    return [force.falloff.strength, force.falloff.min, force.falloff.max]


def defines(forces) -> dict:
    exponents = {f.falloff.integer_strength for f in forces}
    if len(exponents) == 1 and None not in exponents:
        return {"WIND_FALLOFF_POW": exponents.pop()}
    return {}


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    return {"falloff": Force("wind", strength=0.5, falloff=Falloff(1.0, 0.0, 2.5),
                             position=tuple(rng.uniform(-1, 1, 3)))}


KIND = ForceKind(
    name="wind",
    summary="a push along the force's point taken as a direction vector (the original's "
            "wind), weakened by a distance falloff",
    role=POINT,
    keys=(keys.STRENGTH, keys.NOISE, keys.FALLOFF, keys.PARTICLE),
    source="forces/wind.cl",
    accel=accel,
    params=params,
    param_names=("FALLOFF", "MIN", "MAX"),
    defines=defines,
    samples=samples,
)
