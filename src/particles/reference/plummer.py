"""Plummer-sphere initial conditions (Aarseth, Henon & Wielen 1974), in NumPy.

Units: G * M_total = 1 and scale radius ``a`` (default 1). The density is
``rho(r) = 3 M / (4 pi a^3) * (1 + r^2 / a^2)^(-5/2)``, the potential
``phi(r) = -G M / sqrt(r^2 + a^2)``, and velocities follow the isotropic distribution
function ``f(E) ~ (-E)^(7/2)``. Positions come from inverting the cumulative mass
``M(r) / M = r^3 / (r^2 + a^2)^(3/2)``; speeds from von Neumann rejection on
``g(q) = q^2 (1 - q^2)^(7/2)`` with ``q = v / v_escape``.
"""

from __future__ import annotations

import numpy as np

#: Maximum of g(q) = q^2 (1 - q^2)^(7/2) on [0, 1] is 0.0923 (at q = sqrt(2/9)); 0.1 bounds it.
_G_MAX = 0.1


def _isotropic(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` unit vectors uniform on the sphere."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def plummer_sphere(n: int, rng: np.random.Generator, *, scale: float = 1.0, gm: float = 1.0,
                   r_max: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities, (n, 3) float64 each, of ``n`` equal-mass bodies.

    Radii beyond ``r_max * scale`` are drawn again (the untruncated sphere puts 1.5% of
    its mass beyond 10 scale radii, bodies that would only stretch the scene); the
    velocities still follow the untruncated distribution. The centre of mass is moved
    to the origin and put at rest.
    """
    radii = np.empty(0)
    while len(radii) < n:
        x = rng.uniform(0.0, 1.0, n)
        x = x[x > 0.0]
        r = 1.0 / np.sqrt(x ** (-2.0 / 3.0) - 1.0)
        radii = np.concatenate([radii, r[r <= r_max]])
    radii = radii[:n]
    q = np.empty(0)
    while len(q) < n:
        trial = rng.uniform(0.0, 1.0, 2 * n)
        y = rng.uniform(0.0, _G_MAX, 2 * n)
        q = np.concatenate([q, trial[y < trial**2 * (1.0 - trial**2) ** 3.5]])
    q = q[:n]
    v_escape = np.sqrt(2.0 * gm / scale) * (1.0 + radii**2) ** -0.25
    pos = scale * radii[:, None] * _isotropic(rng, n)
    vel = (q * v_escape)[:, None] * _isotropic(rng, n)
    pos -= pos.mean(axis=0)
    vel -= vel.mean(axis=0)
    return pos, vel


def plummer_energy(gm: float = 1.0, scale: float = 1.0) -> float:
    """Total energy of the untruncated, unsoftened sphere: ``-3 pi G M^2 / (64 a)``."""
    return -3.0 * np.pi * gm / (64.0 * scale)
