"""The one object users drive: :class:`Simulation`.

A :class:`~particles.core.SimulationCore` (the scene compiled for one device, its state
and stepper, read-backs and rendering) with the outputs on top: :meth:`Simulation.run`
writes frames, videos, caches and logs through the frame loop (:mod:`particles.frames`)
and checkpoints its state (:mod:`particles.checkpoint`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

from particles import checkpoint as checkpoints
from particles.core import EXPLOSION_LIMIT, SimulationCore
from particles.engine import verdict
from particles.errors import SceneError
from particles.frames import RunSummary, run_frames
from particles.messages import shown
from particles.scene.limits import MAX_FRAMES, whole_count
from particles.sinks.atomic import check_destination
from particles.sinks.base import Sink
from particles.sinks.outputs import build_sinks

__all__ = ["EXPLOSION_LIMIT", "Simulation"]


class Simulation(SimulationCore):
    """A scene running on one OpenCL device (:class:`~particles.core.SimulationCore`),
    and its outputs.

    >>> sim = Simulation(particles.load("systems/gravity.psys"))  # doctest: +SKIP
    >>> sim.step(10); sim.positions.shape                           # doctest: +SKIP
    >>> sim.run(120, out="out/")                                    # doctest: +SKIP
    """

    def run(self, frames: int, out: str | os.PathLike | None = "out", *,
            format: str = "png8", video: str | os.PathLike | None = None, fps: float = 24,
            cache: str | os.PathLike | None = None, cache_format: str | None = None,
            overwrite: bool = False, energy_log: str | os.PathLike | None = None,
            progress: bool = False, checkpoint_every: int | None = None,
            checkpoint: str | os.PathLike | None = None, resume: bool = False):
        """Simulate ``frames`` frames and write them (``particles-sim run``; see
        docs/outputs.md):

        - ``out``: a folder for ``frame_0001.png``... (None: no frame files), in
          ``format`` ``"png8"`` (default), ``"png16"`` or ``"exr"`` (the ``exr`` extra);
        - ``video``: an ``.mp4`` or ``.webm`` encoded during the run at ``fps`` frames
          per second (the ``video`` extra);
        - ``cache``: the particles of every frame, a USD file (``.usd``, ``.usdc``,
          ``.usda``: the ``usd`` extra; its time codes run at ``fps``) or a folder of PLY
          files (the ``ply`` extra); ``cache_format`` (``"usd"``, ``"ply"``) overrides the
          guess from the path;
        - ``energy_log``: a CSV file getting frame, time, energies and angular momentum
          after every frame (a download and a host evaluation per frame).

        Checkpoints (docs/robustness.md): the state is saved every ``checkpoint_every``
        frames (default 10; 0: never), at a stop at a frame boundary and at the end, into
        ``checkpoint`` (default: ``.particles-sim.checkpoint.npz`` in the frame folder,
        else the PLY cache's; a run writing neither saves none unless given a path).
        ``resume=True`` continues the interrupted run whose checkpoint is there, up to
        frame ``frames`` (the number that run was given, not the frames still to go), so
        that the outputs end as an uninterrupted run's would, byte for byte; the scene,
        seed and device must be that run's, and a video or USD cache cannot be resumed.

        Nothing an earlier run wrote is replaced without ``overwrite`` (or ``resume``:
        then the interrupted run's frames after its checkpoint are redone). Bad choices
        and missing extras are refused before anything is created or simulated; a video
        or a cache is in place only when the run ends well.
        """
        # A Python int from here on: a NumPy integer would wrap in frame arithmetic.
        frames = whole_count(frames, "run() frames", 0, MAX_FRAMES)
        if not isinstance(resume, bool):
            raise TypeError(f"resume must be True or False, not {resume!r}")
        sinks = build_sinks(out, format=format, video=video, fps=fps, cache=cache,
                            cache_format=cache_format, overwrite=overwrite,
                            energy_log=energy_log, resume=resume)
        keeper = checkpoints.checkpointer_for(sinks, checkpoint, checkpoint_every,
                                              resume=resume, overwrite=overwrite)
        return self.write(frames, sinks, keeper, resume=resume, progress=progress)

    def write(self, frames: int, sinks: Sequence[Sink],
              checkpointer: checkpoints.Checkpointer | None = None, *, resume: bool = False,
              progress: bool = False) -> RunSummary:
        """:meth:`run` with its outputs already made (:func:`particles.sinks.outputs.
        build_sinks`, :func:`particles.checkpoint.checkpointer_for`): simulate up to
        frame ``frames`` (with ``resume``: from the checkpoint's frame) and hand every
        frame to ``sinks``."""
        if not resume:
            self._measure_shot(self.frame + frames)  # the frames it runs to
            return run_frames(self, frames, sinks, progress=progress,
                              checkpointer=checkpointer)
        if self.frame != 0:
            raise ValueError(f"run(resume=True) continues a run from its checkpoint on a "
                             f"new Simulation; this one is at frame {self.frame}")
        keeper = checkpointer
        if keeper is None:
            raise ValueError("resuming needs the run's checkpointer (checkpointer_for)")
        # A look first, so that a checkpoint of another run is refused before anything
        # is locked; the frame loop reads it again, whole, under the folder's lock.
        start = keeper.look(self, sinks)
        # The shot runs to frame `frames` (by default, particles-sim run --resume passes
        # the interrupted run's own last frame): exposure "auto" is measured over it as
        # that run measured it. A resume asked to run further measures the longer shot,
        # so an auto exposure can differ from the frames already written.
        self._measure_shot(frames)
        if start > frames:
            raise SceneError(
                f"{shown(keeper.path)}: the checkpoint is of frame {start}, past the "
                f"{int(frames)} frames asked for; expected --frames {start} or more.",
                path=str(keeper.path), value=int(frames), expected=f"frames >= {start}")
        if start == frames:  # that run had finished: nothing is left to do
            return RunSummary(0, self.live_count, 0.0, None,
                              (f"already at frame {start} ({shown(keeper.path)})",))
        summary = run_frames(self, frames - start, sinks, progress=progress,
                             checkpointer=keeper)
        return dataclasses.replace(summary, outputs=(f"resumed from frame {start}",
                                                     *summary.outputs))

    def _measure_shot(self, frames: int) -> None:
        """Measure exposure "auto" over the run's whole shot, frames 1 to ``frames``
        (particles.render.auto), unless a frame was drawn already (its exposure holds)."""
        if self._renderer is None:
            self.shot_length = max(int(frames), 1)

    def save_checkpoint(self, path: str | os.PathLike) -> int:
        """Save the whole state now (:mod:`particles.checkpoint`) to ``path``, atomically;
        returns its size in bytes. :meth:`restore_checkpoint` on a new Simulation of the
        same scene, seed and device continues from it exactly."""
        # Refused before the state is copied back: a folder, a device or a pipe there.
        check_destination(path, "the checkpoint")
        verdict.raise_if_known_broken(self.state)
        if self.count and self.state.healthy_frame != self.frame:
            self.check()
        return checkpoints.write(path, self)

    def restore_checkpoint(self, checkpoint) -> None:
        """Continue from a checkpoint (a path, or one read by
        :func:`particles.checkpoint.read`) of this scene, seed and device: a
        :class:`~particles.errors.CheckpointError` names what differs otherwise."""
        if isinstance(checkpoint, checkpoints.Checkpoint):
            saved = checkpoint
            saved.verify(self)
        else:
            # Verified and checked as it is read.
            saved = checkpoints.read(checkpoint, checkpoints.facts_of(self))
        checkpoints.restore(self, saved)  # checks every value (again, for one read elsewhere)
