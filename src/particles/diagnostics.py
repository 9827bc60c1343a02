"""Diagnostics of a running simulation, computed on the host in float64.

Energies use the potential that matches each force's law and softening (each kind's
``potential_energy``, :mod:`particles.forces`); fixed wells are external potentials.
A scene with a force that has no potential (wind, boids) has no energy: asking for it
is a :class:`~particles.errors.SceneError` naming that force.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from particles.reference import physics
from particles.scene.curves import evaluated

if TYPE_CHECKING:
    from particles.simulation import Simulation


def energy_terms(sim: Simulation) -> dict[str, float]:
    """Kinetic, potential and total energy."""
    pos, vel, mass = sim.positions, sim.velocities, sim.masses
    fixed = fixed_live(sim)
    kinetic = 0.5 * float(np.sum(mass[~fixed] * np.sum(vel[~fixed] ** 2, axis=1)))
    # The forces as they are now (an animated force's potential is the current one's).
    potential = physics.potential_energy(evaluated(sim.system, float(sim.frame)), pos, mass)
    return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}


def angular_momentum(sim: Simulation) -> np.ndarray:
    """Total angular momentum about the origin, ``sum m r x v``, a float64 3-vector."""
    pos, vel, mass = sim.positions, sim.velocities, sim.masses
    moving = ~fixed_live(sim)
    return np.sum(mass[moving, None] * np.cross(pos[moving], vel[moving]), axis=0)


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
