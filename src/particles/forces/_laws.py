"""NumPy helpers shared by the gravity-like kinds' references (float64, never a NaN)."""

from __future__ import annotations

import numpy as np

from particles.scene.model import Softening


def unit_or_zero(r: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``r / d``, or 0 where ``d`` is 0 (a particle on the force's point feels nothing)."""
    safe = np.where(d > 0, d, 1.0)
    return np.where((d > 0)[..., None], r / safe[..., None], 0.0)


def pull(r: np.ndarray, softening: Softening) -> np.ndarray:
    """``dir / (d + 1)^2`` (paper) or ``r / (d^2 + eps^2)^(3/2)`` (Plummer), 0 where singular."""
    d2 = (r * r).sum(axis=-1)
    if softening.plummer:
        s2 = d2 + softening.epsilon**2
        safe = np.where(s2 > 0, s2, 1.0)
        return np.where((s2 > 0)[..., None], r / (safe * np.sqrt(safe))[..., None], 0.0)
    d = np.sqrt(d2)
    return unit_or_zero(r, d) / ((d + 1.0) ** 2)[..., None]


def well_potential(d: np.ndarray, softening: Softening) -> np.ndarray:
    """``phi`` with ``-dphi/dd`` the pull's magnitude: ``-1/(d+1)`` or ``-1/sqrt(d^2+eps^2)``."""
    if softening.plummer:
        s = np.sqrt(d * d + softening.epsilon**2)
        with np.errstate(divide="ignore"):
            return np.where(s > 0, -1.0 / np.where(s > 0, s, 1.0), -np.inf)
    return -1.0 / (d + 1.0)


def falloff_potential(d: np.ndarray, strength: float, lo: float, hi: float) -> np.ndarray:
    """Per unit strength: ``-d/dd phi = 1/(d+1)^k`` inside [lo, hi], constant outside."""
    x = np.clip(d, lo, hi) + 1.0
    return -np.log(x) if strength == 1 else x ** (1.0 - strength) / (strength - 1.0)


def unit_axis(force) -> np.ndarray:
    from particles.scene.limits import direction

    return direction(force.axis)


def falloff_distance(r: np.ndarray, force) -> np.ndarray:
    """d of the falloff (kernels/forces.h): |r|, the distance to the axis, or to the plane."""
    shape = force.falloff.shape
    if shape == "sphere":
        return np.sqrt((r * r).sum(axis=-1))
    a = unit_axis(force)
    along = r @ a
    if shape == "plane":
        return np.abs(along)
    perp = r - along[..., None] * a
    return np.sqrt((perp * perp).sum(axis=-1))


def falloff(r: np.ndarray, force) -> np.ndarray:
    """F = 1 / (d + 1)^strength where min <= d <= max, else 0, for offsets r = p - c."""
    fall = force.falloff
    d = falloff_distance(r, force)
    inside = (d >= fall.min) & (d <= fall.max)
    return np.where(inside, 1.0 / (d + 1.0) ** fall.strength, 0.0)


def trivial_falloff(force) -> bool:
    """Whether the falloff changes nothing within reach (the default, a sphere of
    exponent 0 from 0): the potentials below assume it."""
    fall = force.falloff
    return fall.strength == 0 and fall.min == 0 and fall.shape == "sphere"
