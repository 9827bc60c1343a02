"""Diagnostics of a running simulation, computed on the host in float64.

Energies use the potential that matches each force's law and softening (each kind's
``potential_energy``, :mod:`particles.forces`); fixed wells are external potentials.
A scene with a force that has no potential (wind, boids) has no energy: asking for it
is a :class:`~particles.errors.SceneError` naming that force.

Each diagnostic has two forms: one of the live simulation (which reads its state
back) and one of arrays already on the host (``*_of``: a written frame's
:class:`~particles.snapshot.Snapshot`), which the first is built on, so that both give
the same bits for the same state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from particles.reference import physics
from particles.scene.curves import evaluated

if TYPE_CHECKING:
    from particles.scene.model import System
    from particles.simulation import Simulation


def energy_terms(sim: Simulation) -> dict[str, float]:
    """Kinetic, potential and total energy."""
    return energy_terms_of(sim.system, sim.frame, sim.positions, sim.velocities, sim.masses,
                           fixed_live(sim))


def energy_terms_of(system: System, frame: int, positions: np.ndarray,
                    velocities: np.ndarray, masses: np.ndarray,
                    fixed: np.ndarray) -> dict[str, float]:
    """Kinetic, potential and total energy of live particles' float64 ``positions``
    (n, 3), ``velocities`` (n, 3) and ``masses`` (n,) at ``frame`` of ``system``;
    ``fixed`` (n,) bool: which are fixed in place (they have no kinetic energy)."""
    kinetic = 0.5 * float(np.sum(masses[~fixed] * np.sum(velocities[~fixed] ** 2, axis=1)))
    # The forces as they are now (an animated force's potential is the current one's).
    potential = physics.potential_energy(evaluated(system, float(frame)), positions, masses)
    return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}


def angular_momentum(sim: Simulation) -> np.ndarray:
    """Total angular momentum about the origin, ``sum m r x v``, a float64 3-vector."""
    return angular_momentum_of(sim.positions, sim.velocities, sim.masses, fixed_live(sim))


def angular_momentum_of(positions: np.ndarray, velocities: np.ndarray, masses: np.ndarray,
                        fixed: np.ndarray) -> np.ndarray:
    """:func:`angular_momentum` of live particles' arrays (as :func:`energy_terms_of`)."""
    moving = ~fixed
    return np.sum(masses[moving, None] * np.cross(positions[moving], velocities[moving]),
                  axis=0)


def fixed_live(sim: Simulation) -> np.ndarray:
    """Which live particles are fixed in place."""
    if sim.state.buffers.particle_fixed is None:
        return np.zeros(sim.live_count, dtype=bool)
    return sim.download("particle_fixed")[sim.alive_mask].astype(bool)


def check_energy_defined(system) -> None:
    """Raise the :class:`SceneError` :func:`energy_terms` would, before any work."""
    for i, force in enumerate(system.forces):
        if not physics.force_has_potential(force):
            raise physics.no_potential(system, i)
