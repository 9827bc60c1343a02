"""Reading a state back to the host: the live particles' rows, float64.

Every read is of the slots in use, counted by the launcher (``bytes_down``), then
narrowed to the live ones; a non-finite row is a :class:`~particles.errors.
SimulationError` (particles.engine.verdict).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from particles.engine import verdict
from particles.engine.build import Build
from particles.engine.state import SimState
from particles.engine.stepper import Stepper
from particles.runtime.launch import Launcher


def download(state: SimState, launcher: Launcher, name: str) -> np.ndarray:
    """Slots in use of one state buffer (``particle_pos``...), counted."""
    data = state.download(name)
    launcher.bytes_down += data.nbytes
    launcher.downloads[name] += 1
    return data


#: How a read-back gets one buffer's slots in use (:func:`download`, or a copy already
#: made of the same state: Simulation.downloads_held).
Fetch = Callable[[str], np.ndarray]


def positions(state: SimState, build: Build, fetch: Fetch) -> np.ndarray:
    """Positions of the live particles, (n, 3) float64."""
    verdict.raise_if_known_broken(state)
    pos = fetch("particle_pos")[state.alive_mask(), :3]
    return verdict.finite_or_raise(state, build, pos.astype(np.float64), "positions")


def velocities(state: SimState, stepper: Stepper, fetch: Fetch) -> np.ndarray:
    """Velocities of the live particles, (n, 3) float64. Position Verlet stores none:
    they are estimated to second order as ``(p - p_prev) / dt_prev + a(p) dt_prev / 2``
    (what velocity Verlet carries), with a(p) from the scene's own kernels."""
    build = stepper.build
    verdict.raise_if_known_broken(state)
    alive = state.alive_mask()
    if state.buffers.stores_velocity:
        vel = fetch("particle_vel")[alive, :3].astype(np.float64)
        return verdict.finite_or_raise(state, build, vel, "velocities")
    pos = fetch("particle_pos")[:, :3].astype(np.float64)
    prev = fetch("particle_prev_pos")[:, :3].astype(np.float64)
    dt_prev = float(state.clock.dt_prev)
    with np.errstate(invalid="ignore", over="ignore"):  # a broken state: raised below
        v = (pos - prev) / dt_prev + stepper.acceleration(state) * (dt_prev / 2)
    if state.buffers.particle_fixed is not None:
        v[fetch("particle_fixed").astype(bool)] = 0.0
    return verdict.finite_or_raise(state, build, v[alive], "velocities")


def reverse(state: SimState, stepper: Stepper) -> None:
    """Negate every velocity (position Verlet: make the next position the previous,
    x_{N+1} = 2 x_N - x_{N-1} + a(x_N) dt^2, its "previous" one in reversed time)."""
    s, n = state.buffers, state.count
    if not n:
        return
    if s.stores_velocity:
        vel = s.download("particle_vel", n)
        vel[:, :3] *= -1
        s.upload("particle_vel", vel)
    else:
        pos, prev = s.download("particle_pos", n), s.download("particle_prev_pos", n)
        nxt = pos.astype(np.float64)
        a = stepper.acceleration(state)
        nxt[:, :3] = 2 * nxt[:, :3] - prev[:, :3] + a * state.clock.timestep**2
        if s.particle_fixed is not None:
            fixed = s.download("particle_fixed", n).astype(bool)
            nxt[fixed] = pos[fixed]
        s.upload("particle_prev_pos", nxt.astype(s.real))
    s.queue.finish()
    state.pairs_current = False
