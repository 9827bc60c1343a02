"""Analytic two-body orbits: the exact answers the accuracy problems compare against."""

from __future__ import annotations

import math

import numpy as np


def kepler_position(t: float, e: float, a: float = 1.0, gm: float = 1.0) -> np.ndarray:
    """Position at time ``t`` on a Kepler orbit about a fixed mass at the origin.

    The orbit starts at periapsis ``(a (1 - e), 0, 0)`` moving toward +y. Kepler's
    equation ``E - e sin E = n t`` (``n = sqrt(gm / a^3)``) is solved by Newton's method.
    """
    mean = math.sqrt(gm / a**3) * t
    ecc = mean if e < 0.8 else math.pi
    for _ in range(100):
        step = (ecc - e * math.sin(ecc) - mean) / (1.0 - e * math.cos(ecc))
        ecc -= step
        if abs(step) < 1e-16:
            break
    return np.array([a * (math.cos(ecc) - e), a * math.sqrt(1.0 - e * e) * math.sin(ecc), 0.0])


def periapsis_state(e: float, a: float = 1.0, gm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity at periapsis of the orbit :func:`kepler_position` follows."""
    r = a * (1.0 - e)
    v = math.sqrt(gm * (1.0 + e) / r)
    return np.array([r, 0.0, 0.0]), np.array([0.0, v, 0.0])


def period(a: float = 1.0, gm: float = 1.0) -> float:
    return 2.0 * math.pi * math.sqrt(a**3 / gm)
