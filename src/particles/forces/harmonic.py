"""``harmonic``: a spring to the force's point (kernels/forces/harmonic.cl).

    a = -strength * r * F - damping * v

r = p - c, v the particle's velocity (the integrator's estimate), F the falloff every
point force has. Its potential, without damping and with the default falloff, is
strength * |r|^2 / 2 per unit mass.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff, trivial_falloff
from particles.forces.kind import POINT, ForceKind, Key


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    return -force.strength * r * falloff(r, force)[:, None] - force.damping * vel


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float | None:
    """The spring's energy (None with damping, which takes energy out, or a falloff)."""
    if force.damping != 0 or not trivial_falloff(force) or (force.falloff.max < np.inf and (
            len(pos) and np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1)).max()
            > force.falloff.max)):
        return None
    r = pos - np.asarray(force.position, dtype=np.float64)
    return float(np.sum(mass * 0.5 * force.strength * (r * r).sum(axis=1)))


def params(force) -> list[float]:
    return [force.damping]


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    def point():
        return tuple(rng.uniform(-1, 1, 3))

    return {
        "spring": Force("harmonic", strength=rng.uniform(1, 3), position=point()),
        "damped-plane": Force("harmonic", strength=rng.uniform(1, 3), damping=rng.uniform(0.2, 1),
                              position=point(), axis=tuple(rng.normal(size=3)),
                              falloff=Falloff(1.0, 0.0, 1.0, "plane")),
    }


KIND = ForceKind(
    name="harmonic",
    summary="a spring to the force's point, with optional damping",
    role=POINT,
    keys=(*keys.POINT_KEYS,
          Key("damping", "damping", {"type": "number", "minimum": 0, "default": 0}, 0.0,
              doc="subtracts damping * v (the particle's velocity)")),
    source="forces/harmonic.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("DAMPING",),
    needs_velocity=True,
    has_place=True,
    samples=samples,
)
