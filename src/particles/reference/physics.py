"""NumPy references for the force kernels and the integrator.

Written for clarity, in float64 unless told otherwise, straight from the formulas
that the kernel files cite. Tests compare the OpenCL kernels against these on random
inputs; benchmarks time them as "what a user would write by hand".
"""

from __future__ import annotations

import numpy as np

from particles.scene.model import GRAVITATIONAL_CONSTANT, Force, Softening, System


def _unit_or_zero(r: np.ndarray, d: np.ndarray) -> np.ndarray:
    safe = np.where(d > 0, d, 1.0)
    return np.where((d > 0)[..., None], r / safe[..., None], 0.0)


def _pull(r: np.ndarray, softening: Softening) -> np.ndarray:
    """``dir / (d + 1)^2`` (paper) or ``r / (d^2 + eps^2)^(3/2)`` (Plummer), 0 where singular."""
    d2 = (r * r).sum(axis=-1)
    if softening.plummer:
        s2 = d2 + softening.epsilon**2
        safe = np.where(s2 > 0, s2, 1.0)
        return np.where((s2 > 0)[..., None], r / (safe * np.sqrt(safe))[..., None], 0.0)
    d = np.sqrt(d2)
    return _unit_or_zero(r, d) / ((d + 1.0) ** 2)[..., None]


def gravity_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    """``strength * G * mass`` times the softened pull toward the well."""
    r = np.asarray(force.position, dtype=pos.dtype) - pos
    return _pull(r, force.softening) * (force.strength * GRAVITATIONAL_CONSTANT * force.mass)


def normal_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    """``strength * dir_away / (d + 1)^falloff``, zero outside ``[min, max]``."""
    r = pos - np.asarray(force.position, dtype=pos.dtype)
    d = np.sqrt((r * r).sum(axis=1))
    scale = force.strength / (d + 1.0) ** force.falloff.strength
    inside = (d >= force.falloff.min) & (d <= force.falloff.max)
    return _unit_or_zero(r, d) * np.where(inside, scale, 0.0)[:, None]


def wind_accel(pos: np.ndarray, force: Force) -> np.ndarray:
    """``strength * point / (d + 1)^falloff``, zero outside ``[min, max]``."""
    v = np.asarray(force.position, dtype=pos.dtype)
    d = np.sqrt(((v - pos) ** 2).sum(axis=1))
    scale = force.strength / (d + 1.0) ** force.falloff.strength
    inside = (d >= force.falloff.min) & (d <= force.falloff.max)
    return v[None, :] * np.where(inside, scale, 0.0)[:, None]


def nbody_accel(pos: np.ndarray, mass: np.ndarray, strength: float = 1.0,
                softening: Softening | None = None, chunk: int = 512) -> np.ndarray:
    """``strength * G * sum_j m_j pull(r_ij)`` over all j (self and coincident pairs: 0)."""
    softening = softening or Softening()
    out = np.empty_like(pos)
    for lo in range(0, len(pos), chunk):
        r = pos[None, :, :] - pos[lo:lo + chunk, None, :]
        out[lo:lo + chunk] = (_pull(r, softening) * mass[None, :, None]).sum(axis=1)
    return out * (strength * GRAVITATIONAL_CONSTANT)


def boids_accel(pos: np.ndarray, prev: np.ndarray, dt_prev: float, force: Force) -> np.ndarray:
    """Cohesion, separation and alignment (see kernels/pairwise.cl)."""
    n = len(pos)
    b = force.boids
    vel = (pos - prev) / dt_prev
    out = np.zeros_like(pos)
    if n > 1:
        out += ((pos.sum(0) - pos) / (n - 1) - pos) * (force.strength * b.cohesion)
        out += ((vel.sum(0) - vel) / (n - 1) - vel) * (force.strength * b.alignment)
    r = pos[None, :, :] - pos[:, None, :]
    d = np.sqrt((r * r).sum(axis=2))
    near = (d < b.separation_radius) & ~np.eye(n, dtype=bool)
    out += -(r * near[..., None]).sum(axis=1) * (force.strength * b.separation)
    return out


def total_accel(system: System, pos: np.ndarray, prev: np.ndarray, mass: np.ndarray,
                dt_prev: float) -> np.ndarray:
    """The acceleration every force of ``system`` puts on each particle (noise off)."""
    a = np.zeros_like(pos)
    for force in system.forces:
        if force.kernel == "gravity":
            a += gravity_accel(pos, force)
        elif force.kernel == "normal":
            a += normal_accel(pos, force)
        elif force.kernel == "wind":
            a += wind_accel(pos, force)
        elif force.kernel == "nbody":
            a += nbody_accel(pos, mass, force.strength, force.softening)
        elif force.kernel == "boids":
            a += boids_accel(pos, prev, dt_prev, force)
    return a


def verlet_step(pos: np.ndarray, prev: np.ndarray, accel: np.ndarray, dt: float,
                dt_prev: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Time-corrected position Verlet; returns ``(p_next, p)``."""
    dt_prev = dt if dt_prev is None else dt_prev
    nxt = pos + (pos - prev) * (dt / dt_prev) + accel * (dt * (dt + dt_prev) / 2)
    return nxt, pos


# -- potentials, for the energy diagnostics ---------------------------------------------


def _well_potential(d: np.ndarray, softening: Softening) -> np.ndarray:
    """``phi`` with ``-dphi/dd`` the pull's magnitude: ``-1/(d+1)`` or ``-1/sqrt(d^2+eps^2)``."""
    if softening.plummer:
        s = np.sqrt(d * d + softening.epsilon**2)
        with np.errstate(divide="ignore"):
            return np.where(s > 0, -1.0 / np.where(s > 0, s, 1.0), -np.inf)
    return -1.0 / (d + 1.0)


def _normal_potential(d: np.ndarray, force: Force) -> np.ndarray:
    """Per unit mass: ``-d/dd phi = 1/(d+1)^k`` inside [min, max], constant outside."""
    k = force.falloff.strength
    x = np.clip(d, force.falloff.min, force.falloff.max) + 1.0
    phi = -np.log(x) if k == 1 else x ** (1.0 - k) / (k - 1.0)
    return force.strength * phi


def potential_energy(system: System, pos: np.ndarray, mass: np.ndarray,
                     chunk: int = 512) -> float:
    """The potential matching every force's law and softening, in float64.

    Gravity wells are external potentials; n-body counts each pair once. Wind and
    boids are not conservative: a scene with them has no potential energy.
    """
    total = 0.0
    for force in system.forces:
        if force.kernel == "gravity":
            d = np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1))
            gm = force.strength * GRAVITATIONAL_CONSTANT * force.mass
            total += gm * float(np.sum(mass * _well_potential(d, force.softening)))
        elif force.kernel == "normal":
            d = np.sqrt(((pos - np.asarray(force.position)) ** 2).sum(axis=1))
            total += float(np.sum(mass * _normal_potential(d, force)))
        elif force.kernel == "nbody":
            g = force.strength * GRAVITATIONAL_CONSTANT
            for lo in range(0, len(pos), chunk):
                r = pos[None, :, :] - pos[lo:lo + chunk, None, :]
                d = np.sqrt((r * r).sum(axis=2))
                phi = _well_potential(d, force.softening)
                # Each pair once (j > i); a particle has no energy with itself.
                upper = np.arange(len(pos))[None, :] > np.arange(lo, lo + len(d))[:, None]
                pair = mass[lo:lo + chunk, None] * mass[None, :] * np.where(upper, phi, 0.0)
                total += g * float(pair.sum())
        else:
            from particles.errors import SceneError

            raise SceneError(
                f"{system.source or '<scene>'}: forces: a {force.kernel} force has no "
                f"potential, so the scene's energy is undefined; expected gravity, normal "
                f"and nbody forces only.",
                path=str(system.source), json_path="forces", value=force.kernel,
                expected="conservative forces",
            )
    return total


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
