"""NumPy references of the whole scene's forces and of the integrators.

Written for clarity, in float64, straight from the formulas the kernel files cite. Each
force kind's own reference (its acceleration and potential) lives in its module
(:mod:`particles.forces`); this module sums them over a scene. Tests compare the OpenCL
kernels against these on random inputs; benchmarks time them as "what a user would
write by hand".
"""

from __future__ import annotations

import numpy as np

from particles.errors import SceneError
from particles.forces import kinds
from particles.messages import shown
from particles.scene.model import Force, Softening, System


def gravity_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    return force.kind.accel(pos, np.zeros_like(pos), force)


def normal_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    return force.kind.accel(pos, np.zeros_like(pos), force)


def wind_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    return force.kind.accel(pos, np.zeros_like(pos), force)


def nbody_accel(pos: np.ndarray, mass: np.ndarray, strength: float = 1.0,
                softening: Softening | None = None) -> np.ndarray:
    """``strength * G * sum_j m_j pull(r_ij)`` over all j (self and coincident pairs: 0)."""
    force = Force("nbody", strength=strength, softening=softening or Softening())
    return force.kind.accel(pos, np.zeros_like(pos), mass, force)


def boids_accel(pos: np.ndarray, prev: np.ndarray, dt_prev: float, force: Force) -> np.ndarray:
    """Cohesion, separation and alignment, velocities from previous positions."""
    return force.kind.accel(pos, (pos - prev) / dt_prev, np.ones(len(pos)), force)


def in_group(system: System, item, emitter: np.ndarray) -> np.ndarray:
    """Which particles, by emitter index (-1: initial), a force or collider acts on
    (``System.group_mask``: bit 0 initial, bit k + 1 emitter k)."""
    mask = system.group_mask(item)
    return ((mask >> (np.asarray(emitter, dtype=np.int64) + 1)) & 1).astype(bool)


def total_accel(system: System, pos: np.ndarray, vel: np.ndarray, mass: np.ndarray,
                time: float = 0.0, seed: int | None = None,
                emitter: np.ndarray | None = None) -> np.ndarray:
    """The acceleration every force of ``system`` puts on each particle (noise off);
    ``vel`` is the velocity the integrator gives velocity-dependent forces, ``time`` and
    ``seed`` (default: the scene's) what time-dependent and seeded fields see. With
    ``emitter`` (each particle's emitter index, -1 initial), a force with an ``emitters``
    list acts only on its group's particles (without, on all: pair forces have none)."""
    a = np.zeros_like(pos, dtype=np.float64)
    for force in system.forces:
        kind = force.kind
        if kind.needs_time:
            term = kind.accel(pos, vel, force, time=time,
                              seed=system.seed if seed is None else seed)
        elif kind.is_point:
            term = kind.accel(pos, vel, force)
        else:
            term = kind.accel(pos, vel, mass, force)
        if force.emitters is not None and emitter is not None:
            term = np.where(in_group(system, force, emitter)[:, None], term, 0.0)
        a += term
    return a


def verlet_step(pos: np.ndarray, prev: np.ndarray, accel: np.ndarray, dt: float,
                dt_prev: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Time-corrected position Verlet; returns ``(p_next, p)``."""
    dt_prev = dt if dt_prev is None else dt_prev
    nxt = pos + (pos - prev) * (dt / dt_prev) + accel * (dt * (dt + dt_prev) / 2)
    return nxt, pos


def force_has_potential(force: Force) -> bool:
    """Whether this force has a potential (its kind's, and none of its options, such as a
    falloff, makes it something else: the kind's function gives None then). A force
    restricted to some emitters' particles is not counted: the energy sums would need
    each particle's emitter, which the energy's callers do not carry."""
    if force.emitters is not None:
        return False
    energy = force.kind.potential_energy
    return energy is not None and energy(np.zeros((0, 3)), np.zeros(0), force) is not None


def has_potential(system: System) -> bool:
    """Whether every force of the scene has a potential (its energy is defined)."""
    return all(force_has_potential(f) for f in system.forces)


def potential_energy(system: System, pos: np.ndarray, mass: np.ndarray) -> float:
    """The potential matching every force's law and softening, in float64.

    Gravity wells are external potentials; n-body counts each pair once. Wind and
    boids are not conservative: a scene with them has no potential energy.
    """
    total = 0.0
    for i, force in enumerate(system.forces):
        energy = force.kind.potential_energy
        value = (None if energy is None or force.emitters is not None
                 else energy(pos, mass, force))
        if value is None:
            raise no_potential(system, i)
        total += value
    return total


def no_potential(system: System, index: int) -> SceneError:
    force = system.forces[index]
    conservative = ", ".join(f.kind.name for f in system.forces if force_has_potential(f))
    with_potential = sorted({name for name, kind in _kinds().items() if kind.potential_energy})
    why = ("acts on some emitters' particles only (emitters)" if force.emitters is not None
           else "has no potential" if force.kind.potential_energy is None
           else "has no potential with this falloff")
    return SceneError(
        f"{shown(system.source or '<scene>')}: forces[{index}]: a {force.kernel} force {why}, so "
        f"the scene's energy is undefined: got {force.kernel}; expected forces with a "
        f"potential only ({', '.join(with_potential)}; gravity with the default falloff, "
        f"normal with a spherical one).",
        path=str(system.source) if system.source else None, json_path=f"forces[{index}]",
        value=force.kernel, expected=conservative or "forces with a potential")


def _kinds():

    return kinds()


# -- integrators, one step each, for a velocity state ------------------------------------


def velocity_step(name: str, accel, x: np.ndarray, v: np.ndarray,
                  dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of ``euler``, ``symplectic-euler``, ``leapfrog`` or ``rk4`` for x'' = accel(x)."""
    if name == "euler":
        return x + v * dt, v + accel(x) * dt
    if name == "symplectic-euler":
        v1 = v + accel(x) * dt
        return x + v1 * dt, v1
    if name == "leapfrog":
        v_half = v + accel(x) * (dt / 2)
        x1 = x + v_half * dt
        return x1, v_half + accel(x1) * (dt / 2)
    if name == "rk4":
        k1x, k1v = v, accel(x)
        k2x, k2v = v + dt / 2 * k1v, accel(x + dt / 2 * k1x)
        k3x, k3v = v + dt / 2 * k2v, accel(x + dt / 2 * k2x)
        k4x, k4v = v + dt * k3v, accel(x + dt * k3x)
        return (x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x),
                v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))
    raise ValueError(f"no velocity-state integrator {name!r}")
