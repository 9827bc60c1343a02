"""``gravity``: a well at a fixed point (kernels/forces/gravity.cl).

    a = strength * G * mass * dir / (d + 1)^2                     (the paper's law)
    a = strength * G * mass * r / (d^2 + eps^2)^(3/2)             (softening "plummer")

d the distance to the well, r the vector toward it, dir = r / d; a particle on the
well feels nothing.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import pull, well_potential
from particles.forces.kind import POINT, ForceKind, Key
from particles.scene.model import GRAVITATIONAL_CONSTANT


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = np.asarray(force.position, dtype=np.float64) - pos
    return pull(r, force.softening) * (force.strength * GRAVITATIONAL_CONSTANT * force.mass)


def potential_energy(pos: np.ndarray, mass: np.ndarray, force) -> float:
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
    keys=(keys.STRENGTH, keys.NOISE,
          Key("mass", "mass", {"type": "number", "default": 1}, 1.0, doc="the well's mass"),
          keys.PARTICLE, keys.SOFTENING),
    source="forces/gravity.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("GM", "PLUMMER", "EPS2"),
    has_place=True,
    samples=samples,
)
