"""What a state check found, in words: the :class:`~particles.errors.SimulationError`
of a state that is not finite or has exploded.

A healthy state is remembered as such (the frame named by the next error says since
when it went unchecked); a non-finite one for good (:attr:`SimState.broken`: nothing
more is read or drawn from it).
"""

from __future__ import annotations

import numpy as np

from particles.engine.build import Build
from particles.engine.state import SimState
from particles.errors import SimulationError

#: A particle beyond the range limit whose last step moved it by at most this fraction
#: of its distance from the origin is standing there (placed by the scene, or drifting
#: slowly), not flying off: an instability grows a position by a large fraction of
#: itself per step, and even a constant velocity that reached the limit from near the
#: origin moves 1 / (steps so far) of it per step, more than this before a million steps.
STILL_FRACTION = 1e-6


def raise_if_known_broken(state: SimState) -> None:
    if state.broken is not None:
        raise SimulationError(state.broken)


def judge(state: SimState, build: Build, nonfinite: int, exploded: int,
          what: str = "positions") -> None:
    """The verdict of a state check: ``nonfinite`` live particles whose ``what`` is not
    finite, ``exploded`` finite ones beyond the range limit.

    "Blew up" is said only of a state with something non-finite or flying off beyond
    the limit; particles that stand there (:data:`STILL_FRACTION`) are the scene's
    placement, and the message says so. The frame named is the one the check ran at;
    where earlier frames went unchecked the message gives the range it happened in."""
    if not (nonfinite or exploded):
        state.healthy_frame = state.frame
        return
    limit = f"{float(build.limit):.0e}"
    still = count_still_far(state, build) if exploded else 0
    parts = []
    if nonfinite:
        parts.append(f"{nonfinite:,} particle(s) with non-finite {what}")
    if exploded:
        parts.append(f"{exploded:,} particle(s) beyond |x| = {limit}"
                     + (f", {still:,} of them standing still" if still else ""))
    timestep = state.clock.timestep
    if not nonfinite and still == exploded:
        precision = build.system.integration.precision
        fix = f"keep the scene within {limit} of the origin"
        if precision == "float32":
            fix += ' or set "integration": {"precision": "float64"}'
        raise SimulationError(
            f"frame {state.frame}: {exploded:,} particle(s) stand beyond |x| = {limit}, the "
            f"range limit of {precision} positions (past it squared distances overflow, "
            f"so the forces on them and their image are meaningless). They are not "
            f"moving: this is where the scene put them, not an instability. Nothing was "
            f"written from this state; {fix}.")
    healthy, now = state.healthy_frame, state.frame
    if healthy is not None and healthy >= now - 1:
        when = f"frame {now}: the simulation blew up"
    elif healthy is None:
        when = f"frame {now}: the simulation blew up (found by the first state check)"
    else:
        when = (f"frame {now}: the simulation blew up in frames {healthy + 1}-{now} (found "
                f"at frame {now}, the first state check since frame {healthy}; a run "
                f"checks every frame it writes, one writing none only its last)")
    message = (
        f"{when}: {', '.join(parts)}; nothing was written from this state. The "
        f"integration is unstable here: try a smaller integration.timestep (now "
        f"{timestep:g}) or more integration.substeps.")
    if nonfinite:
        state.broken = message
    raise SimulationError(message)


def count_still_far(state: SimState, build: Build) -> int:
    """Live particles beyond the range limit that their last step moved by at most
    STILL_FRACTION of their distance (read back: only ever on the way to an error)."""
    pos = state.download("particle_pos")[:, :3].astype(np.float64)
    if state.buffers.stores_velocity:
        moved = state.download("particle_vel")[:, :3] * float(state.clock.dt_prev)
    else:
        moved = pos - state.download("particle_prev_pos")[:, :3]
    with np.errstate(invalid="ignore", over="ignore"):
        size = np.abs(pos).max(axis=1)
        far = state.alive_mask() & np.isfinite(size) & (size > build.limit)
        still = np.abs(moved).max(axis=1) <= STILL_FRACTION * size  # NaN: not still
    return int((far & still).sum())


def finite_or_raise(state: SimState, build: Build, values: np.ndarray, what: str
                    ) -> np.ndarray:
    """``values`` (live particles' rows), after making sure they are all finite: one
    reduction on the healthy path (a sum of finite reals can overflow only in
    float64's far range, then the rows are counted exactly)."""
    with np.errstate(invalid="ignore", over="ignore"):
        if np.isfinite(values.sum()):
            return values
        bad = int((~np.isfinite(values).all(axis=1)).sum())
    if bad:
        judge(state, build, bad, 0, what)
    return values
