"""The frame loop behind ``particles-sim run`` and :meth:`Simulation.run`.

Each frame is simulated on the device; a frame is rendered only when some output sink
needs the image (:mod:`particles.sinks`), its depth only when some sink needs that, and
nothing is copied back that no sink reads. Every sink checks, before anything is
created or simulated, that it can write; then they are opened, fed every frame and
closed, every one of them, also when the run stops early (``completed`` tells them
which: a video or a cache is put in place only after a whole run).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from particles.errors import SceneError
from particles.sinks import DEPTH, IMAGE, FrameOutput, Sink, frame_name

__all__ = ["RunSummary", "frame_name", "run_frames"]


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
        where = "".join(f", {text}" for text in self.outputs)
        return (f"{self.frames} frames, {self.live_particles:,} live particles, "
                f"{self.seconds:.2f} s, {self.fps:.1f} frames/s{where}")


def _check_clashes(sinks: Sequence[Sink]) -> None:
    for sink in sinks:
        for path in sink.paths():
            for other in sinks:
                if other is not sink and other.claims(path):
                    raise SceneError(
                        f"{path}: two outputs of this run would write the same file; expected "
                        f"each output at a path of its own.", path=str(path),
                        expected="distinct output paths")


def run_frames(sim, frames: int, sinks: Sequence[Sink], *, progress: bool = False) -> RunSummary:
    """Simulate ``frames`` frames, handing each to ``sinks``.

    Without a sink that renders, the state is still checked once at the end, so a
    blown-up run never reports success."""
    if frames < 0:
        raise SceneError(f"frames: got {frames}; expected a non-negative number of frames.",
                         value=frames, expected="frames >= 0")
    first, last = sim.frame + 1, sim.frame + frames
    for sink in sinks:
        sink.check(sim, first, last)
    _check_clashes(sinks)
    depth = any(DEPTH in s.needs for s in sinks)
    renders = depth or any(IMAGE in s.needs for s in sinks)
    if renders:
        sim.build_output_programs()  # compile before the clock: the summary times frames
    opened: list[Sink] = []
    completed = False
    bar = _progress_bar(frames) if progress else None
    start = time.perf_counter()
    try:
        for sink in sinks:
            sink.open(sim, first, last)
            opened.append(sink)
        if sim.frame == 0:
            initial = FrameOutput(0, sim)
            for sink in sinks:
                if sink.wants_initial:
                    sink.write(initial)
        for _ in range(frames):
            sim.step()
            out = FrameOutput(sim.frame, sim, sim.render() if renders else None)
            if depth:
                out.depth = sim.render_depth()  # after render(): the same projection
            for sink in sinks:
                sink.write(out)
            if bar is not None:
                bar.update(1)
        if not renders:
            sim.check()
        sim.runtime.queue.finish()
        completed = True
    finally:
        if bar is not None:
            bar.close()
        failure = _close_all(opened, completed)
    if failure is not None:  # the run itself went well: its first closing error
        raise failure
    seconds = time.perf_counter() - start
    folders = (getattr(s, "folder", None) for s in sinks if IMAGE in s.needs)
    png = next((f for f in folders if f is not None), None)
    return RunSummary(frames, sim.live_count, seconds, png, tuple(s.summary() for s in sinks))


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
