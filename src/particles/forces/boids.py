"""``boids``: Reynolds' flocking rules as accelerations (kernels/pairwise.cl, HAS_BOIDS;
with ``radius``, kernels/grid.cl).

    cohesion   * (centroid of the neighbours - p_i)
  + separation * sum over neighbours closer than separationRadius of (p_i - p_j)
  + alignment  * (mean velocity of the neighbours - v_i)

each weight times ``strength``. Without ``radius`` (the original's behaviour) the
neighbours of cohesion and alignment are all the other particles; with it, those within
``radius`` (a perception radius), found through a uniform grid of spatial hashing, so
the cost grows as particles x neighbours, not particles squared (separation acts within
``separationRadius`` either way). Several boids forces add their weights and must share
one ``separationRadius`` and one ``radius``. Velocities are what the integrator carries
(position Verlet: ``(p - p_prev) / dt_prev``). No potential.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces.kind import PAIR, ForceKind, Key, first_difference

#: Rows of the pair matrix evaluated at once (bounds the temporaries).
CHUNK = 512


def accel(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, force) -> np.ndarray:
    n = len(pos)
    out = np.zeros((n, 3))
    if force.radius is None and n > 1:
        out += ((pos.sum(0) - pos) / (n - 1) - pos) * (force.strength * force.cohesion)
        out += ((vel.sum(0) - vel) / (n - 1) - vel) * (force.strength * force.alignment)
    for lo in range(0, n, CHUNK):
        rows = slice(lo, min(n, lo + CHUNK))
        r = pos[None, :, :] - pos[rows, None, :]
        d2 = (r * r).sum(axis=2)
        others = np.ones_like(d2, dtype=bool)
        others[np.arange(rows.stop - lo), np.arange(lo, rows.stop)] = False
        near = (d2 < force.separation_radius**2) & others
        out[rows] += -(r * near[..., None]).sum(axis=1) * (force.strength * force.separation)
        if force.radius is not None:
            seen = (d2 < force.radius**2) & others
            k = seen.sum(axis=1)
            has = (k > 0)[:, None]
            centroid = (seen[..., None] * pos[None, :, :]).sum(axis=1) / np.maximum(k, 1)[:, None]
            mean_v = (seen[..., None] * vel[None, :, :]).sum(axis=1) / np.maximum(k, 1)[:, None]
            out[rows] += np.where(has, (centroid - pos[rows]) * (force.strength * force.cohesion)
                                  + (mean_v - vel[rows]) * (force.strength * force.alignment), 0.0)
    return out


def params(forces) -> list[float]:
    return [sum(f.strength * f.cohesion for f in forces),
            sum(f.strength * f.separation for f in forces),
            sum(f.strength * f.alignment for f in forces),
            forces[0].separation_radius,
            forces[0].radius or 0.0]


def needs_neighbour_grid(forces) -> bool:
    """With a perception radius the neighbours come from the grid (kernels/grid.cl)."""
    return forces[0].radius is not None


def check(forces) -> tuple[int, str, str, str] | None:
    """Several boids forces add their weights and share their radii."""
    for attr, key in (("separation_radius", "separationRadius"), ("radius", "radius")):
        k = first_difference(forces, attr)
        if k is not None:
            return (k, key, f"boids forces with different {key}",
                    f"the {key} of the first boids force ({getattr(forces[0], attr)})")
    return None


def samples(rng) -> dict:
    from particles.scene.model import Force

    return {"weights": Force("boids", cohesion=rng.uniform(0.2, 0.8), separation=2.0,
                             separation_radius=0.1, alignment=rng.uniform(0.1, 0.5)),
            "perception": Force("boids", cohesion=rng.uniform(0.2, 0.8), separation=2.0,
                                separation_radius=0.08, alignment=rng.uniform(0.1, 0.5),
                                radius=0.25)}


KIND = ForceKind(
    name="boids",
    summary="flocking: cohesion, separation and alignment over the neighbours",
    role=PAIR,
    keys=(
        keys.STRENGTH, keys.NO_NOISE, keys.IGNORED_PARTICLE,
        Key("cohesion", "cohesion", {"type": "number", "default": 0.01}, 0.01,
            doc="pull towards the neighbours' centre"),
        Key("separation", "separation", {"type": "number", "default": 1.0}, 1.0,
            doc="push away from neighbours closer than separationRadius"),
        Key("separationRadius", "separation_radius",
            {"type": "number", "exclusiveMinimum": 0, "default": 0.1}, 0.1,
            doc="distance below which separation acts"),
        Key("alignment", "alignment", {"type": "number", "default": 0.125}, 0.125,
            doc="steer towards the neighbours' mean velocity"),
        Key("radius", "radius",
            {"type": "number", "exclusiveMinimum": 0,
             "x-expected": "a number > 0 (no radius: every other particle is a neighbour)"},
            None, doc="perception radius of cohesion and alignment (none: all particles)"),
    ),
    source="pairwise.cl",
    accel=accel,
    params=params,
    param_names=("COHESION", "SEPARATION", "ALIGNMENT", "RADIUS", "PERCEPTION"),
    needs_velocity=True,
    needs_neighbour_grid=needs_neighbour_grid,
    check=check,
    samples=samples,
)
