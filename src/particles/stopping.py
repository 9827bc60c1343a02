"""Stopping at a frame boundary: what a signal handler asks for, and where it is acted on.

The CLI's handlers for SIGINT and SIGTERM call :func:`request_stop`; a run's frame loop
(:func:`particles.frames.run_frames`) holds the first request until the frame in hand
has been handed to every output, and :func:`stop_point` raises it there. This module
imports nothing but the standard library, so that ``particles-sim`` installs its
handlers before NumPy, pyopencl or the scene loader are imported: a signal in those
first few hundred milliseconds is then one line too, not Python's traceback.
"""

from __future__ import annotations

__all__ = ["request_stop", "reset_stop", "stop_point", "stop_requested"]


class _Stop:
    """A stop requested by a signal handler (:func:`request_stop`): kept until the
    process is done with it (:func:`reset_stop`), so that one whose exception was lost
    (raised where Python only prints it, in a weakref callback or a ``__del__``) is
    raised again at the next :func:`stop_point`."""

    #: Whether a run's frame loop is under way: a first request is then held.
    holding = False
    requested: BaseException | None = None


_STOP = _Stop()


def request_stop(exc: BaseException) -> None:
    """Stop with ``exc`` (an :class:`~particles.errors.Interrupted`), for a signal
    handler. While :func:`particles.frames.run_frames` runs, the first request is held
    until the frame being simulated has been handed to every output (a frame boundary)
    and raised there; a second one, or one outside a run, is raised at once."""
    first = _STOP.requested is None
    if first:
        _STOP.requested = exc
    if first and _STOP.holding:
        return
    raise exc


def stop_point() -> None:
    """Raise the stop requested so far, if any (the CLI calls this between its steps;
    :func:`particles.frames.run_frames` at every frame boundary)."""
    if _STOP.requested is not None:
        raise _STOP.requested


def stop_requested() -> BaseException | None:
    """The stop requested so far (None: none)."""
    return _STOP.requested


def reset_stop() -> None:
    """Forget a stop request (a new command begins)."""
    _STOP.requested = None
    _STOP.holding = False
