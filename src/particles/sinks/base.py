"""The output sink protocol: what a run writes, one sink per kind of output.

The frame loop (:func:`particles.frames.run_frames`) asks every sink, before anything
is created or simulated, to :meth:`~Sink.check` that it can write (refusing with a
:class:`~particles.errors.SceneError` naming the path), then opens them all, hands each
written frame to every sink, and closes them. A sink says what it reads from the
device (:attr:`~Sink.needs`); the loop renders or downloads only what some sink needs.
A new output format is one sink.

Sinks that write files also have, and the loop uses where present:

- ``folders()``: ``{folder: exclusive}``, the folders the run locks before it touches
  them (:mod:`particles.sinks.lock`), exclusively for a folder of numbered files;
- ``stale(name)``: whether a file name there is one of the sink's temporary files
  (removed, when a killed run left it, by a later run that holds the folder alone);
- ``flush()``: wait for the writes in flight and raise the first failure, before the
  run counts as complete;
- ``kept()``: what an interrupted run left, in words ("frames 1..7 written to out"), or
  None.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from particles.simulation import Simulation

#: What a sink can ask the loop for, each frame.
IMAGE = "image"  # the rendered frame (Simulation.render)
STATE = "state"  # the simulation itself, to read what it needs (energies, positions)
DEPTH = "depth"  # the per-pixel depth of the nearest particle (Simulation.render_depth)


@dataclass
class FrameOutput:
    """One frame handed to the sinks: its number (frames counted from 0, the initial
    state), the simulation, and the rendered image when some sink needs it."""

    frame: int
    sim: Simulation
    #: Linear light: (h, w) float32 for grey scenes, (h, w, 3) for colour ones.
    image: np.ndarray | None = None
    #: Per pixel, the camera depth of the nearest particle drawn there (inf: none), for
    #: formats that store depth (EXR's Z); None unless a sink needs DEPTH.
    depth: np.ndarray | None = None


@runtime_checkable
class Sink(Protocol):
    """One kind of output of a run."""

    #: What the sink reads each frame (IMAGE, STATE).
    needs: frozenset[str]
    #: Whether the sink also gets the initial state (frame 0) of a run from frame 0.
    wants_initial: bool

    def check(self, sim: Simulation, first: int, last: int) -> None:
        """Refuse, before anything is created, what this sink could not write (frames
        ``first`` .. ``last``)."""

    def paths(self) -> tuple[Path, ...]:
        """The files this sink writes outside a folder of its own (for clash checks)."""

    def claims(self, path: Path) -> bool:
        """Whether this sink writes ``path``."""

    def open(self, sim: Simulation, first: int, last: int) -> None:
        """Create what the sink writes into (after every sink's check passed)."""

    def write(self, out: FrameOutput) -> None:
        """Write one frame."""

    def close(self, completed: bool) -> None:
        """Finish (``completed``: the run reached its last frame); wait for any writer."""

    def summary(self) -> str:
        """A few words for the run's summary line ("frames in out/")."""
