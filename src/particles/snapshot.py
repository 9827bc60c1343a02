"""One written frame, read back from the device once: :class:`Snapshot`.

The frame loop (:func:`particles.frames.run_frames`) takes one snapshot per written
frame with exactly the per-particle arrays its sinks declare (their ``needs``), and
every sink writes from it: no sink reads the live simulation. Each state buffer is then
copied back once a frame however many sinks read it, and position Verlet's velocities,
which are estimated by evaluating the accelerations on the device, are evaluated once.
Energies and angular momentum are computed on the host from the snapshot's arrays
(:mod:`particles.diagnostics`), bit for bit what :meth:`Simulation.energy_terms` and
:meth:`Simulation.angular_momentum` give for the same state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from particles import diagnostics

if TYPE_CHECKING:
    from particles.scene.model import System
    from particles.simulation import Simulation

#: The per-particle arrays a sink can ask for, each a field of :class:`Snapshot` and
#: each in the order of :attr:`Simulation.positions` (live particles only).
POSITIONS = "positions"  # (n, 3) float64, Simulation.positions
VELOCITIES = "velocities"  # (n, 3) float64, Simulation.velocities
MASSES = "masses"  # (n,) float64, Simulation.masses
FIXED = "fixed"  # (n,) bool: fixed in place (diagnostics.fixed_live)
IDS = "ids"  # (n,) int64, Simulation.ids (kept on the host: no copy from the device)
AGES = "ages"  # (n,) float64, Simulation.ages (host side too)
COLORS = "colors"  # (n, 3) float64 linear RGB, Simulation.colors; None for a grey scene
DEATHS = "deaths"  # (n,) int32, Simulation.deaths (host side); None when nothing dies
EMITTERS = "emitter_indices"  # (n,) int32, Simulation.emitter_indices (host side; -1: initial)
ARRAYS = frozenset({POSITIONS, VELOCITIES, MASSES, FIXED, IDS, AGES, COLORS, DEATHS,
                    EMITTERS})
#: What energies and angular momentum are computed from.
ENERGY = frozenset({POSITIONS, VELOCITIES, MASSES, FIXED})


@dataclass(frozen=True)
class Snapshot:
    """The state of one written frame: its number (0: the initial state), simulated time
    and timestep, and the arrays that the run's sinks asked for (None where none did;
    ``colors`` is None for a grey scene too)."""

    frame: int
    time: float
    #: The step between frames' substeps (Simulation.timestep), for unit conversions.
    timestep: float
    positions: np.ndarray | None = None
    velocities: np.ndarray | None = None
    masses: np.ndarray | None = None
    fixed: np.ndarray | None = None
    ids: np.ndarray | None = None
    ages: np.ndarray | None = None
    colors: np.ndarray | None = None
    deaths: np.ndarray | None = None
    emitter_indices: np.ndarray | None = None

    def energy_terms(self, system: System) -> dict[str, float]:
        """Kinetic, potential and total energy under ``system``'s forces (needs
        :data:`ENERGY`)."""
        return diagnostics.energy_terms_of(system, self.frame, *self._energy_arrays())

    def angular_momentum(self) -> np.ndarray:
        """Total angular momentum about the origin, float64 3-vector (needs
        :data:`ENERGY`)."""
        return diagnostics.angular_momentum_of(*self._energy_arrays())

    def _energy_arrays(self) -> tuple[np.ndarray, ...]:
        arrays = (self.positions, self.velocities, self.masses, self.fixed)
        if any(a is None for a in arrays):
            missing = sorted(n for n in ENERGY if getattr(self, n) is None)
            raise ValueError(f"energies need the snapshot's {', '.join(missing)}, which no "
                             f"sink of the run asked for")
        return arrays


def take_snapshot(sim: Simulation, wanted: frozenset[str]) -> Snapshot:
    """The current state of ``sim`` with the arrays named in ``wanted`` (of
    :data:`ARRAYS`), each buffer copied back once (:meth:`Simulation.downloads_held`)."""
    unknown = wanted - ARRAYS
    if unknown:
        raise ValueError(f"unknown snapshot arrays: {', '.join(sorted(unknown))}")
    arrays: dict[str, np.ndarray | None] = {}
    with sim.downloads_held():
        # In the order a sink read them before, so that a broken state is reported by
        # the same read (positions before velocities).
        for name in (POSITIONS, VELOCITIES, MASSES, FIXED, IDS, AGES, COLORS, DEATHS,
                     EMITTERS):
            if name in wanted:
                array = diagnostics.fixed_live(sim) if name == FIXED else getattr(sim, name)
                if array is not None:
                    array.flags.writeable = False  # shared by every sink of the frame
                arrays[name] = array
    return Snapshot(sim.frame, sim.time, sim.timestep, **arrays)
