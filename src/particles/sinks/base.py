"""The output sink protocol: what a run writes, one sink per kind of output.

The frame loop (:func:`particles.frames.run_frames`) asks every sink, before anything
is created or simulated, to :meth:`~Sink.check` that it can write (refusing with a
:class:`~particles.errors.SceneError` naming the path), then opens them all, hands each
written frame to every sink, and closes them. A sink says what it reads from the
device (:attr:`~Sink.needs`); the loop renders or downloads only what some sink needs,
once a frame however many sinks need it: a sink writes from the frame it is handed
(:class:`FrameOutput`: the image, the depth and a :class:`~particles.snapshot.Snapshot`
of the state) and never reads the simulation itself. :meth:`~Sink.check` and
:meth:`~Sink.open` get the scene (:class:`~particles.scene.model.System`) for its static
facts (resolution, tonemap, source). A new output format is one sink.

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

from particles.snapshot import (
    AGES,
    ARRAYS,
    COLORS,
    DEATHS,
    EMITTERS,
    ENERGY,
    FIXED,
    IDS,
    MASSES,
    POSITIONS,
    VELOCITIES,
    Snapshot,
)

if TYPE_CHECKING:
    from particles.scene.model import System

__all__ = ["AGES", "ARRAYS", "COLORS", "DEATHS", "DEPTH", "EMITTERS", "ENERGY", "FIXED", "IDS",
           "IMAGE", "MASSES", "POSITIONS", "STATE", "VELOCITIES", "FrameOutput", "Sink", "Snapshot",
           "snapshot_arrays"]

#: What a sink can ask the loop for, each frame: the per-particle arrays of
#: :mod:`particles.snapshot` (POSITIONS, VELOCITIES, MASSES, FIXED, IDS, AGES, COLORS,
#: DEATHS, EMITTERS;
#: ENERGY for what energies are computed from), and
IMAGE = "image"  # the rendered frame (Simulation.render)
DEPTH = "depth"  # the per-pixel depth of the nearest particle (Simulation.render_depth)
ALPHA = "alpha"  # the premultiplied alpha of the "over" particles (Simulation.alpha)
STATE = "state"  # every array of the snapshot (for a sink that wants the whole state)


def snapshot_arrays(needs: frozenset[str]) -> frozenset[str]:
    """The snapshot's arrays among ``needs`` (STATE: all of them)."""
    return ARRAYS if STATE in needs else frozenset(needs) & ARRAYS


@dataclass
class FrameOutput:
    """One frame handed to the sinks: its number (frames counted from 0, the initial
    state), the snapshot of its state, and the rendered image when some sink needs it."""

    frame: int
    #: The arrays the run's sinks declared, read back once for all of them.
    snapshot: Snapshot
    #: Linear light: (h, w) float32 for grey scenes, (h, w, 3) for colour ones.
    image: np.ndarray | None = None
    #: Per pixel, the camera depth of the nearest particle drawn there (inf: none), for
    #: formats that store depth (EXR's Z); None unless a sink needs DEPTH.
    depth: np.ndarray | None = None
    #: Per pixel, the premultiplied alpha of the particles composited "over" (EXR's A);
    #: None unless a sink needs ALPHA and the scene composites "over".
    alpha: np.ndarray | None = None


@runtime_checkable
class Sink(Protocol):
    """One kind of output of a run."""

    #: What the sink reads each frame (IMAGE, DEPTH, snapshot arrays such as POSITIONS).
    needs: frozenset[str]
    #: Whether the sink also gets the initial state (frame 0) of a run from frame 0.
    wants_initial: bool

    def check(self, system: System, first: int, last: int) -> None:
        """Refuse, before anything is created, what this sink could not write (frames
        ``first`` .. ``last`` of ``system``)."""

    def paths(self) -> tuple[Path, ...]:
        """The files this sink writes outside a folder of its own (for clash checks)."""

    def claims(self, path: Path) -> bool:
        """Whether this sink writes ``path``."""

    def open(self, system: System, first: int, last: int) -> None:
        """Create what the sink writes into (after every sink's check passed)."""

    def write(self, out: FrameOutput) -> None:
        """Write one frame (from ``out`` alone)."""

    def close(self, completed: bool) -> None:
        """Finish (``completed``: the run reached its last frame); wait for any writer."""

    def summary(self) -> str:
        """A few words for the run's summary line ("frames in out/")."""
