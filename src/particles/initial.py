"""The particles present at frame 0, generated on the host from the scene's seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from particles.scene.model import InitialParticles


@dataclass(frozen=True)
class InitialState:
    position: np.ndarray  # (n, 3) float64
    velocity: np.ndarray  # (n, 3) float64
    mass: np.ndarray  # (n,) float64
    fixed: np.ndarray  # (n,) bool


def initial_state(spec: InitialParticles, rng: np.random.Generator) -> InitialState:
    """Explicit particles as given, else ``count`` uniform in the box at rest (the paper)."""
    if spec.particles:
        ps = spec.particles
        return InitialState(
            position=np.array([p.position for p in ps], dtype=np.float64).reshape(-1, 3),
            velocity=np.array([p.velocity for p in ps], dtype=np.float64).reshape(-1, 3),
            mass=np.array([p.mass for p in ps], dtype=np.float64),
            fixed=np.array([p.fixed for p in ps], dtype=bool),
        )
    n = spec.count
    lo = np.asarray(spec.box_min, dtype=np.float64)
    hi = np.asarray(spec.box_max, dtype=np.float64)
    position = lo + (hi - lo) * rng.random((n, 3))
    mass = rng.uniform(spec.mass_range[0], spec.mass_range[1], n)
    return InitialState(position, np.zeros((n, 3)), mass, np.zeros(n, dtype=bool))
