"""``gravity``: a well at a fixed point (kernels/forces/gravity.cl).

    a = strength * G * mass * dir / (d + 1)^2 * F                 (the paper's law)
    a = strength * G * mass * r / (d^2 + eps^2)^(3/2) * F         (softening "plummer")

d the distance to the well, r the vector toward it, dir = r / d, F the falloff every
point force has (1 by default); a particle on the well feels nothing.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff, pull, trivial_falloff, well_potential
from particles.forces.kind import POINT, ForceKind, Key
from particles.scene.model import GRAVITATIONAL_CONSTANT


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = np.asarray(force.position, dtype=np.float64) - pos
    gm = force.strength * GRAVITATIONAL_CONSTANT * force.mass
    return pull(r, force.softening) * gm * falloff(-r, force)[:, None]


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float | None:
    """The well's potential (None where a falloff makes it something else)."""
    if not trivial_falloff(force):
        return None
    d = np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1))
    gm = force.strength * GRAVITATIONAL_CONSTANT * force.mass
    return gm * float(np.sum(mass * well_potential(d, force.softening)))


def params(force) -> list[float]:
    return [GRAVITATIONAL_CONSTANT * force.mass, 1.0 if force.softening.plummer else 0.0,
            force.softening.epsilon**2]


def samples(rng) -> dict:
    """A well under each law: the paper's, Plummer-softened and Newtonian."""
    from particles.scene.model import Force, Softening

    def point():
        return tuple(rng.uniform(-1, 1, 3))

    return {
        "paper": Force("gravity", strength=rng.uniform(0.5, 2), mass=3e10, position=point()),
        "plummer": Force("gravity", mass=1e10, position=point(),
                         softening=Softening("plummer", 0.3)),
        "newton": Force("gravity", mass=1e9, position=point(),
                        softening=Softening("plummer", 0.0)),
    }


KIND = ForceKind(
    name="gravity",
    summary="a well at the force's point pulling every particle (the paper's law, or "
            "Plummer-softened Newtonian gravity)",
    role=POINT,
    keys=(*keys.POINT_KEYS,
          Key("mass", "mass", {"type": "number", "default": 1}, 1.0, doc="the well's mass"),
          keys.SOFTENING),
    source="forces/gravity.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("GM", "PLUMMER", "EPS2"),
    has_place=True,
    samples=samples,
)
