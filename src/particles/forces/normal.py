"""``normal``: a push away from the force's point (kernels/forces/normal.cl; the paper's
figure 4).

    a = strength * dir_away / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff_potential, unit_or_zero
from particles.forces.kind import POINT, ForceKind


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    d = np.sqrt((r * r).sum(axis=1))
    fall = force.falloff
    scale = force.strength / (d + 1.0) ** fall.strength
    inside = (d >= fall.min) & (d <= fall.max)
    return unit_or_zero(r, d) * np.where(inside, scale, 0.0)[:, None]


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float:
    d = np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1))
    fall = force.falloff
    phi = force.strength * falloff_potential(d, fall.strength, fall.min, fall.max)
    return float(np.sum(mass * phi))


def params(force) -> list[float]:
    return [force.falloff.strength, force.falloff.min, force.falloff.max]


def defines(forces) -> dict:
    """The falloff exponent as multiplications when every normal force shares one small
    non-negative integer (else powr at run time)."""
    exponents = {f.falloff.integer_strength for f in forces}
    if len(exponents) == 1 and None not in exponents:
        return {"NORMAL_FALLOFF_POW": exponents.pop()}
    return {}


def samples(rng) -> dict:
    """An integer falloff exponent inside a distance range, and a general exponent."""
    from particles.scene.model import Falloff, Force

    return {
        "int-falloff": Force("normal", strength=rng.uniform(0.5, 2), falloff=Falloff(2.0, 0.1, 1.5),
                             position=tuple(rng.uniform(-1, 1, 3))),
        "real-falloff": Force("normal", falloff=Falloff(1.5, 0.0, 10000.0),
                              position=tuple(rng.uniform(-1, 1, 3))),
    }


KIND = ForceKind(
    name="normal",
    summary="a push away from the force's point, weakened by a distance falloff",
    role=POINT,
    keys=(keys.STRENGTH, keys.NOISE, keys.FALLOFF, keys.PARTICLE),
    source="forces/normal.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("FALLOFF", "MIN", "MAX"),
    defines=defines,
    has_place=True,
    samples=samples,
)
