"""``boids``: Reynolds' flocking rules as accelerations (kernels/pairwise.cl, HAS_BOIDS).

    cohesion   * (centroid of the others - p_i)
  + separation * sum over neighbours closer than separationRadius of (p_i - p_j)
  + alignment  * (mean velocity of the others - v_i)

each weight times ``strength``. Several boids forces add their weights and must share
one ``separationRadius``. Velocities are what the integrator carries (position Verlet:
``(p - p_prev) / dt_prev``). No potential.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces.kind import PAIR, ForceKind, Key, first_difference


def accel(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, force) -> np.ndarray:
    n = len(pos)
    out = np.zeros((n, 3))
    if n > 1:
        out += ((pos.sum(0) - pos) / (n - 1) - pos) * (force.strength * force.cohesion)
        out += ((vel.sum(0) - vel) / (n - 1) - vel) * (force.strength * force.alignment)
    r = pos[None, :, :] - pos[:, None, :]
    d = np.sqrt((r * r).sum(axis=2))
    near = (d < force.separation_radius) & ~np.eye(n, dtype=bool)
    out += -(r * near[..., None]).sum(axis=1) * (force.strength * force.separation)
    return out


def params(forces) -> list[float]:
    return [sum(f.strength * f.cohesion for f in forces),
            sum(f.strength * f.separation for f in forces),
            sum(f.strength * f.alignment for f in forces),
            forces[0].separation_radius]


def check(forces) -> tuple[int, str, str, str] | None:
    """Several boids forces add their weights and share one separation radius."""
    k = first_difference(forces, "separation_radius")
    if k is None:
        return None
    return (k, "separationRadius", "boids forces with different separationRadius",
            f"the separationRadius of the first boids force ({forces[0].separation_radius})")


def samples(rng) -> dict:
    from particles.scene.model import Force

    return {"weights": Force("boids", cohesion=rng.uniform(0.2, 0.8), separation=2.0,
                             separation_radius=0.1, alignment=rng.uniform(0.1, 0.5))}


KIND = ForceKind(
    name="boids",
    summary="flocking: cohesion, separation and alignment over the other particles",
    role=PAIR,
    keys=(
        keys.STRENGTH, keys.NO_NOISE, keys.IGNORED_PARTICLE,
        Key("cohesion", "cohesion", {"type": "number", "default": 0.01}, 0.01,
            doc="pull towards the others' centre"),
        Key("separation", "separation", {"type": "number", "default": 1.0}, 1.0,
            doc="push away from neighbours closer than separationRadius"),
        Key("separationRadius", "separation_radius",
            {"type": "number", "exclusiveMinimum": 0, "default": 0.1}, 0.1,
            doc="distance below which separation acts"),
        Key("alignment", "alignment", {"type": "number", "default": 0.125}, 0.125,
            doc="steer towards the others' mean velocity"),
    ),
    source="pairwise.cl",
    accel=accel,
    params=params,
    param_names=("COHESION", "SEPARATION", "ALIGNMENT", "RADIUS"),
    needs_velocity=True,
    check=check,
    samples=samples,
)
