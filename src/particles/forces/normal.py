"""``normal``: a push away from the force's point (kernels/forces/normal.cl; the paper's
figure 4).

    a = strength * dir_away * F

F the falloff every point force has: 1 / (d + 1)^falloff.strength inside
[falloff.min, falloff.max], else 0.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff, falloff_potential, unit_or_zero
from particles.forces.kind import POINT, ForceKind


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    d = np.sqrt((r * r).sum(axis=1))
    return unit_or_zero(r, d) * (force.strength * falloff(r, force))[:, None]


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float | None:
    """Its potential for a spherical falloff (None for a tube or a plane)."""
    if force.falloff.shape != "sphere":
        return None
    d = np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1))
    fall = force.falloff
    phi = force.strength * falloff_potential(d, fall.strength, fall.min, fall.max)
    return float(np.sum(mass * phi))


def params(force) -> list[float]:
    return []


def samples(rng) -> dict:
    """An integer falloff exponent inside a distance range, a general exponent, and the
    tube and plane shapes."""
    from particles.scene.model import Falloff, Force

    def point():
        return tuple(rng.uniform(-1, 1, 3))

    return {
        "int-falloff": Force("normal", strength=rng.uniform(0.5, 2),
                             falloff=Falloff(2.0, 0.1, 1.5), position=point()),
        "real-falloff": Force("normal", falloff=Falloff(1.5, 0.0, 10000.0), position=point()),
        "tube": Force("normal", falloff=Falloff(1.0, 0.0, 1.2, "tube"), position=point(),
                      axis=tuple(rng.normal(size=3))),
        "plane": Force("normal", falloff=Falloff(2.0, 0.05, 0.8, "plane"), position=point(),
                       axis=tuple(rng.normal(size=3))),
    }


KIND = ForceKind(
    name="normal",
    summary="a push away from the force's point, weakened by a distance falloff",
    role=POINT,
    keys=keys.POINT_KEYS,
    source="forces/normal.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=(),
    has_place=True,
    samples=samples,
)
