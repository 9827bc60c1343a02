"""What the device needs to know about a scene's forces: ``-D`` defines and parameters.

Point forces (gravity wells, normal forces, wind) are packed into one small
``force_params`` array, read from ``__constant`` memory by ``kernels/forces.h``;
each kind's layout below must match the ``*_STRIDE`` comment of its kernel file.
Pairwise forces (n-body, boids) become compile-time defines of ``kernels/pairwise.cl``.
A scene compiles in only the kinds it contains.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from particles.errors import SceneError
from particles.scene.model import GRAVITATIONAL_CONSTANT, Force, System

Define = str | int | float | bool | None

#: Per kind, the parameters packed for each force, in kernel order.
POINT_FORCE_LAYOUT: dict[str, tuple[Callable[[Force], float], ...]] = {
    "gravity": (
        lambda f: f.position[0],
        lambda f: f.position[1],
        lambda f: f.position[2],
        lambda f: f.strength,
        lambda f: f.mass,
        lambda f: f.noise,
        lambda f: 1.0 if f.softening.plummer else 0.0,
        lambda f: f.softening.epsilon**2,
    ),
    "normal": (
        lambda f: f.position[0],
        lambda f: f.position[1],
        lambda f: f.position[2],
        lambda f: f.strength,
        lambda f: f.falloff.strength,
        lambda f: f.falloff.min,
        lambda f: f.falloff.max,
        lambda f: f.noise,
    ),
}
POINT_FORCE_LAYOUT["wind"] = POINT_FORCE_LAYOUT["normal"]

#: Kinds whose falloff exponent is compiled as multiplications when it is a shared integer.
_FALLOFF_KINDS = ("normal", "wind")
PAIR_FORCE_KINDS = ("nbody", "boids")


def point_force_params(system: System, dtype: type = np.float32) -> tuple[np.ndarray, dict]:
    """The packed ``force_params`` array and the defines that locate each kind in it."""
    values: list[float] = []
    defines: dict[str, Define] = {}
    for kind, layout in POINT_FORCE_LAYOUT.items():
        forces = system.forces_of(kind)
        if not forces:
            continue
        key = kind.upper()
        defines[f"HAS_{key}"] = True
        defines[f"{key}_COUNT"] = len(forces)
        defines[f"{key}_OFFSET"] = len(values)
        for force in forces:
            values.extend(get(force) for get in layout)
        if kind in _FALLOFF_KINDS:
            exponents = {f.integer_falloff for f in forces}
            if len(exponents) == 1 and None not in exponents:
                defines[f"{key}_FALLOFF_POW"] = exponents.pop()
    if any(f.noise > 0 for f in system.forces if f.kernel in POINT_FORCE_LAYOUT):
        defines["FORCE_NOISE"] = True
    # OpenCL has no zero-sized buffers; a scene without point forces never reads this.
    params = np.array(values or [0.0], dtype=dtype)
    return params, defines


def pair_force_defines(system: System) -> dict[str, Define]:
    """Defines of ``pairwise.cl``: empty when the scene has no n-body and no boids force."""
    defines: dict[str, Define] = {}
    nbody = system.forces_of("nbody")
    if nbody:
        defines["HAS_NBODY"] = True
        # Several n-body forces obey the same law: their strengths add.
        defines["NBODY_STRENGTH"] = float(sum(f.strength for f in nbody))
        softenings = {f.softening for f in nbody}
        if len(softenings) > 1:
            raise SceneError(
                f"{system.source or '<scene>'}: forces: nbody forces with different softening: "
                f"got {sorted(s.law for s in softenings)}; expected one softening for all of them.",
                path=str(system.source), json_path="forces", expected="one nbody softening",
            )
        softening = softenings.pop()
        if softening.plummer:
            defines["NBODY_PLUMMER"] = True
            defines["NBODY_EPS2"] = float(softening.epsilon**2)
    boids = system.forces_of("boids")
    if boids:
        defines["HAS_BOIDS"] = True
        defines["BOIDS_COHESION"] = float(sum(f.strength * f.boids.cohesion for f in boids))
        defines["BOIDS_SEPARATION"] = float(sum(f.strength * f.boids.separation for f in boids))
        defines["BOIDS_ALIGNMENT"] = float(sum(f.strength * f.boids.alignment for f in boids))
        defines["BOIDS_RADIUS"] = float(max(f.boids.separation_radius for f in boids))
    if defines:
        defines["GRAVITATIONAL_CONSTANT"] = GRAVITATIONAL_CONSTANT
    return defines
