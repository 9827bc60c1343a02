"""``nbody``: every particle attracts every other one (kernels/pairwise.cl, HAS_NBODY).

    a_i = strength * G * sum_j m_j * dir_ij / (d_ij + 1)^2                 (the paper's law)
    a_i = strength * G * sum_j m_j * r_ij / (d_ij^2 + eps^2)^(3/2)         (softening "plummer")

Coincident particles contribute nothing. Several nbody forces obey one law: their
strengths add, and they must share one softening.
"""

from __future__ import annotations

import json

import numpy as np

from particles.forces import keys
from particles.forces._laws import pull, well_potential
from particles.forces.kind import PAIR, ForceKind, first_difference
from particles.scene.model import GRAVITATIONAL_CONSTANT

#: Rows of the pair matrix evaluated at once (bounds the temporaries).
CHUNK = 512


def accel(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, force) -> np.ndarray:
    """``strength * G * sum_j m_j pull(r_ij)`` over all j (self and coincident pairs: 0)."""
    out = np.empty_like(pos, dtype=np.float64)
    for lo in range(0, len(pos), CHUNK):
        r = pos[None, :, :] - pos[lo:lo + CHUNK, None, :]
        out[lo:lo + CHUNK] = (pull(r, force.softening) * mass[None, :, None]).sum(axis=1)
    return out * (force.strength * GRAVITATIONAL_CONSTANT)


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float:
    """Each pair once; a particle has no energy with itself."""
    g = force.strength * GRAVITATIONAL_CONSTANT
    total = 0.0
    for lo in range(0, len(pos), CHUNK):
        r = pos[None, :, :] - pos[lo:lo + CHUNK, None, :]
        d = np.sqrt((r * r).sum(axis=2))
        phi = well_potential(d, force.softening)
        upper = np.arange(len(pos))[None, :] > np.arange(lo, lo + len(d))[:, None]
        total += g * float((mass[lo:lo + CHUNK, None] * mass[None, :]
                            * np.where(upper, phi, 0.0)).sum())
    return total


def params(forces) -> list[float]:
    return [sum(f.strength for f in forces) * GRAVITATIONAL_CONSTANT,
            forces[0].softening.epsilon**2]


def defines(forces) -> dict:
    return {"NBODY_PLUMMER": True} if forces[0].softening.plummer else {}


def check(forces) -> tuple[int, str, str, str] | None:
    """Every nbody force of a scene obeys one law: one softening for all."""
    k = first_difference(forces, "softening")
    if k is None:
        return None
    first = json.dumps(forces[0].softening.to_json())
    return (k, "softening", "nbody forces with different softening (they share one law)",
            f"the softening of the first nbody force ({first})")


def samples(rng) -> dict:
    from particles.scene.model import Force, Softening

    return {"paper": Force("nbody", strength=rng.uniform(0.5, 2)),
            "plummer": Force("nbody", softening=Softening("plummer", 0.05)),
            "newton": Force("nbody", softening=Softening("plummer", 0.0))}


KIND = ForceKind(
    name="nbody",
    summary="every particle pulled by every other one's mass (all pairs)",
    role=PAIR,
    keys=(keys.STRENGTH, keys.NO_NOISE, keys.IGNORED_PARTICLE, keys.SOFTENING),
    source="pairwise.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("GS", "EPS2"),
    defines=defines,
    check=check,
    samples=samples,
)
