"""The frame loop behind ``particles-sim run`` and :meth:`Simulation.run`.

Each frame is simulated on the device; a frame is rendered only when some output sink
needs the image (:mod:`particles.sinks`), its depth only when some sink needs that, and
nothing is copied back that no sink reads: the arrays the sinks declare are read back
once per written frame into a :class:`~particles.snapshot.Snapshot`, which every sink
writes from (none reads the simulation itself). Every sink checks, before anything is
created or simulated, that it can write; then they are opened, fed every frame and
closed, every one of them, also when the run stops early (``completed`` tells them
which: a video or a cache is put in place only after a whole run).

Between the checks and the opening, the run locks the folders it writes into
(:mod:`particles.sinks.lock`; one run per frame folder), checks again under the locks
and removes what a killed run left there (its temporary files). A stop asked for by a
signal handler through :func:`request_stop` (the CLI's, for SIGINT and SIGTERM) is held
until the frame in hand has been handed to every output; the run then closes its
outputs and raises :class:`~particles.errors.Interrupted`, which says what is on disk.
A failure to write a file stops the run the same way, with an
:class:`~particles.errors.OutputError` (docs/robustness.md).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from particles.errors import Interrupted, OptionalDependencyError, SceneError
from particles.scene.limits import frames_from
from particles.sinks import DEPTH, IMAGE, FrameOutput, Sink, frame_name, snapshot_arrays
from particles.sinks.atomic import shown
from particles.sinks.lock import LOCK_NAME, FolderLocks, remove_stale
from particles.snapshot import take_snapshot
from particles.stopping import _STOP, request_stop, reset_stop, stop_point, stop_requested

if TYPE_CHECKING:  # particles.checkpoint needs NumPy: this module stays light to import
    from particles.checkpoint import Checkpointer

__all__ = ["RunSummary", "check_outputs", "frame_name", "request_stop", "reset_stop",
           "run_frames", "stop_point", "stop_requested"]


@dataclass(frozen=True)
class RunSummary:
    frames: int
    live_particles: int
    seconds: float
    out: Path | None
    outputs: tuple[str, ...] = ()

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def line(self) -> str:
        if not self.frames and not self.seconds:  # a resumed run that had finished
            return f"nothing to do: {', '.join(self.outputs) or 'no frames asked for'}"
        where = "".join(f", {text}" for text in self.outputs)
        return (f"{self.frames} frames, {self.live_particles:,} live particles, "
                f"{self.seconds:.2f} s, {self.fps:.1f} frames/s{where}")


def _check_clashes(sinks: Sequence[Sink]) -> None:
    for sink in sinks:
        for path in sink.paths():
            if path.name == LOCK_NAME:
                raise SceneError(
                    f"{shown(path)}: is the name of the lock file runs hold in their output "
                    f"folders; expected another name.", path=str(path),
                    expected=f"a name other than {LOCK_NAME}")
            for other in sinks:
                if other is not sink and other.claims(path):
                    raise SceneError(
                        f"{shown(path)}: two outputs of this run would write the same file; "
                        f"expected each output at a path of its own.", path=str(path),
                        expected="distinct output paths")


def check_outputs(sim, sinks: Sequence[Sink], first: int, last: int,
                  checkpointer: Checkpointer | None = None) -> None:
    """Every sink's :meth:`~particles.sinks.Sink.check` for frames ``first`` .. ``last``
    (and the checkpoint's), then that no two write the same file. ``sim`` needs only its
    ``system`` here (the sinks get only that), so the CLI checks the outputs before it
    sets up a device."""
    _check_clashes([*sinks, *([checkpointer] if checkpointer is not None else [])])
    if checkpointer is not None:  # first: an earlier run's checkpoint says what to do
        checkpointer.check(sim)
    for sink in sinks:
        sink.check(sim.system, first, last)


def _folders(sinks: Sequence[Sink]) -> dict[Path, bool]:
    wanted: dict[Path, bool] = {}
    for sink in sinks:
        for folder, exclusive in getattr(sink, "folders", dict)().items():
            wanted[folder] = wanted.get(folder, False) or exclusive
    return wanted


def _remove_stale(sinks: Sequence[Sink], locks: FolderLocks, before: float) -> None:
    """In each folder held alone, the temporary files its sinks' killed runs left."""
    for folder in locks.alone_in():
        tests = [sink.stale for sink in sinks if hasattr(sink, "stale") and any(
            os.path.realpath(f) == str(folder) for f in getattr(sink, "folders", dict)())]
        remove_stale(folder, tests, before)


def _interrupted(stop: BaseException, done: int | None, first: int,
                 opened: Sequence[Sink]) -> Interrupted:
    written = tuple(k for s in opened if (k := getattr(s, "kept", lambda: None)()))
    frame = done if done is not None and done >= first else None
    return Interrupted(getattr(stop, "signal", signal.SIGINT), frame, written)


def _flush(sinks: Sequence[Sink]) -> None:
    """Wait for the frames still being written; a failure stops the run."""
    for sink in sinks:
        flush = getattr(sink, "flush", None)
        if flush is not None:
            flush()


def run_frames(sim, frames: int, sinks: Sequence[Sink], *, progress: bool = False,
               checkpointer: Checkpointer | None = None) -> RunSummary:
    """Simulate ``frames`` frames, handing each to ``sinks``.

    Without a sink that renders, the state is still checked once at the end, so a
    blown-up run never reports success. The sinks are checked, their folders locked
    (:mod:`particles.sinks.lock`: another run writing there is refused before anything
    is touched) and checked again under the locks, then opened, fed and closed. A
    KeyboardInterrupt (Ctrl-C, or a stop held for a frame boundary by
    :func:`request_stop`) ends in an :class:`~particles.errors.Interrupted` saying what
    is on disk, after every sink was closed.

    ``checkpointer`` (:mod:`particles.checkpoint`) saves the state every few frames,
    once the outputs hold every frame up to it, at a stop at a frame boundary (after the
    outputs were closed) and at the end."""

    # A resumed run starts at its checkpoint's frame, restored under the locks below.
    resuming = checkpointer is not None and checkpointer.resume
    start = sim.frame if not resuming else checkpointer.start
    if start is None:
        raise ValueError("run_frames: a resuming checkpointer must look() first")
    frames = frames_from(start, frames, "frames")
    first, last = start + 1, start + frames
    check_outputs(sim, sinks, first, last, checkpointer)
    keeper = [checkpointer] if checkpointer is not None else []
    if checkpointer is not None:
        checkpointer.last = last
    depth = any(DEPTH in s.needs for s in sinks)
    renders = depth or any(IMAGE in s.needs for s in sinks)
    arrays = _arrays(sinks)  # read back once a written frame, for every sink
    if renders:
        # The frames' buffers fit, or the run is refused now: before a folder is made.
        sim.preflight_render(depth=depth, written=True)
        sim.build_output_programs()  # compile before the clock: the summary times frames
    opened: list[Sink] = []
    completed = False
    done: int | None = None  # the last frame every sink was handed
    boundary = True  # whether the simulation stands at the end of frame `done`
    stop: BaseException | None = None
    error: BaseException | None = None
    failure: BaseException | None = None
    bar = _progress_bar(frames) if progress else None
    locks = FolderLocks()
    started = time.time()
    holding, _STOP.holding = _STOP.holding, True
    start = time.perf_counter()
    try:
        stop_point()  # one requested while the run was checked and compiled
        locks.acquire(_folders([*sinks, *keeper]))
        if resuming:  # read under the lock: the checkpoint is the folder's own now
            checkpointer.restore_into(sim, sinks)
        # Again, now that no other run can write.
        check_outputs(sim, sinks, first, last, checkpointer)
        _remove_stale([*sinks, *keeper], locks, started)
        locks.share()
        if checkpointer is not None:
            checkpointer.open()
        for sink in sinks:
            sink.open(sim.system, first, last)
            opened.append(sink)
        initial = [s for s in sinks if s.wants_initial]
        if sim.frame == 0 and not resuming:  # a resumed run's frame 0 is in its checkpoint
            if initial:
                snapshot = take_snapshot(sim, _arrays(initial))
                for sink in initial:
                    sink.write(FrameOutput(0, snapshot))
            if checkpointer is not None and checkpointer.due(0):
                # Once frame 0's outputs are on disk: a run killed before its first
                # checkpoint can still be resumed.
                checkpointer.schedule(sim, sinks)
        stop_point()
        for _ in range(frames):
            boundary = False
            sim.step()
            image = sim.render() if renders else None
            # The depth after render(): the same projection.
            nearest = sim.render_depth() if depth else None
            out = FrameOutput(sim.frame, take_snapshot(sim, arrays), image, nearest,
                              sim.alpha if image is not None else None)
            for sink in sinks:
                sink.write(out)
            done = sim.frame
            if checkpointer is not None and checkpointer.due(sim.frame):
                checkpointer.schedule(sim, sinks)  # written once the frames are on disk
            boundary = True
            if bar is not None:
                bar.update(1)
            stop_point()
        if not renders:
            sim.check()
        sim.runtime.queue.finish()
        _flush(sinks)  # the frames still being written: a failure stops the run
        if checkpointer is not None:
            checkpointer.save(sim, sinks)
        completed = True
    except KeyboardInterrupt as exc:
        stop = exc
    except BaseException as exc:
        error = exc
    if bar is not None:
        bar.close()
    try:
        failure = _close_all(opened, completed)
        stop = stop or _STOP.requested  # one requested while the outputs were closed too
        if (stop is not None and error is None and failure is None and boundary
                and checkpointer is not None and opened and done == sim.frame):
            try:  # a clean stop: the outputs are closed, every frame is on disk
                checkpointer.save(sim, sinks)
            except Exception:  # the stop is reported; its kept() names the checkpoint left
                pass
    finally:
        if checkpointer is not None:
            checkpointer.close()
        locks.release()
        if isinstance(error, (SceneError, OptionalDependencyError)) and done is None:
            # Refused (exit 2) before any frame: it leaves no folder it made (each only
            # where still empty). A run that failed while it ran keeps its folders.
            locks.remove_created()
        _STOP.holding = holding
    if error is not None:  # what stopped the run is what is reported
        raise error
    if stop is not None:
        raise _interrupted(stop, done, first, [*opened, *keeper]) from None
    if failure is not None:  # the run itself went well: its first closing error
        raise failure
    seconds = time.perf_counter() - start
    folders = (getattr(s, "folder", None) for s in sinks if IMAGE in s.needs)
    png = next((f for f in folders if f is not None), None)
    summaries = [s.summary() for s in sinks]
    if checkpointer is not None and checkpointer.saved is not None:
        summaries.append(f"checkpoint of frame {checkpointer.saved}")
    return RunSummary(frames, sim.live_count, seconds, png, tuple(summaries))


def _arrays(sinks: Sequence[Sink]) -> frozenset[str]:
    """The snapshot arrays some sink of ``sinks`` needs."""
    return frozenset().union(*(snapshot_arrays(s.needs) for s in sinks))


def _close_all(opened: Sequence[Sink], completed: bool) -> BaseException | None:
    """Close every opened sink, the last opened first, even when one fails (each must
    finish or clean up its files); the first failure is returned, not raised, so that an
    error that stopped the run is the one reported."""
    failure = None
    for sink in reversed(opened):
        try:
            sink.close(completed)
        except BaseException as exc:
            failure = failure or exc
    return failure


def _progress_bar(total: int):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", file=sys.stderr, dynamic_ncols=True, leave=False)
