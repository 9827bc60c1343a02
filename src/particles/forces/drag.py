"""``drag``: air resistance, linear and quadratic in the speed (kernels/forces/drag.cl).

    a = -strength * (linear * v + quadratic * |v| * v) * F

v the particle's velocity (the integrator's estimate), F the falloff every point force
has, measured from the force's point (with the default falloff, drag acts everywhere).
No potential: it takes energy out.
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff
from particles.forces.kind import POINT, ForceKind, Key


def accel(pos: np.ndarray, vel: np.ndarray, force) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    speed = np.sqrt((vel * vel).sum(axis=1))
    scale = -force.strength * falloff(r, force)
    return (force.linear * vel + force.quadratic * speed[:, None] * vel) * scale[:, None]


def params(force) -> list[float]:
    return [force.linear, force.quadratic]


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    # The tests take one step of dt = 0.5 with two such forces: a total linear coefficient
    # k near 1 / dt would stop every particle dead in that step (Verlet's update scales
    # the motion by 1 - k dt), leaving nothing to compare, so k dt stays at most 0.6.
    return {
        "linear": Force("drag", strength=rng.uniform(0.5, 1), linear=rng.uniform(0.2, 0.6)),
        "quadratic-sphere": Force("drag", linear=0.2, quadratic=rng.uniform(1, 3),
                                  position=tuple(rng.uniform(-1, 1, 3)),
                                  falloff=Falloff(1.0, 0.0, 1.5)),
    }


KIND = ForceKind(
    name="drag",
    summary="air resistance: linear and quadratic in the particle's speed",
    role=POINT,
    keys=(*keys.POINT_KEYS,
          Key("linear", "linear", {"type": "number", "minimum": 0, "default": 1}, 1.0,
              doc="the part of the drag in proportion to the velocity"),
          Key("quadratic", "quadratic", {"type": "number", "minimum": 0, "default": 0}, 0.0,
              doc="the part in proportion to the speed times the velocity")),
    source="forces/drag.cl",
    accel=accel,
    params=params,
    param_names=("LINEAR", "QUADRATIC"),
    needs_velocity=True,
    samples=samples,
)
