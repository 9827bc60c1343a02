"""The frame loop behind ``particles-sim run`` and :meth:`Simulation.run`.

Each frame is simulated on the device; only frames that are written are rendered and
copied back. PNG encoding happens on a small writer pool so that it overlaps with the
next frames' simulation, and every file is written atomically (temporary name, then
rename): an interrupted run leaves whole frames only, and never touches frames it did
not write.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from particles.errors import SceneError
from particles.png import write_png

#: Frames that may wait for encoding before the simulation waits for the writers.
MAX_PENDING_FRAMES = 4


@dataclass(frozen=True)
class RunSummary:
    frames: int
    live_particles: int
    seconds: float
    out: Path | None

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def line(self) -> str:
        where = f", frames in {self.out}" if self.out else ""
        return (f"{self.frames} frames, {self.live_particles:,} live particles, "
                f"{self.seconds:.2f} s, {self.fps:.1f} frames/s{where}")


def frame_name(number: int, last: int) -> str:
    """``frame_0001.png``: zero-padded to four digits, or more when ``last`` needs them."""
    return f"frame_{number:0{max(4, len(str(last)))}d}.png"


def prepare_output(out: Path, first: int, last: int, overwrite: bool) -> None:
    """Create ``out``; refuse (before simulating anything) to replace frames already there."""
    if out.exists() and not out.is_dir():
        raise SceneError(
            f"{out}: the output path is a file; expected a folder for the frames (-o DIR).",
            path=str(out), expected="a folder",
        )
    if not overwrite and out.is_dir():
        existing = {p.name for p in out.glob("frame_*.png")}
        clash = [name for n in range(first, last + 1) if (name := frame_name(n, last)) in existing]
        if clash:
            raise SceneError(
                f"{out}: already holds {clash[0]} from an earlier run; expected an empty or new "
                f"folder. Pass --overwrite (overwrite=True) to replace those frames, or choose "
                f"another -o.",
                path=str(out), value=clash[0], expected="no existing frames",
            )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SceneError(f"{out}: cannot create the output folder: {exc.strerror}.",
                         path=str(out), expected="a writable folder") from None


def run_frames(sim, frames: int, out: Path | None, *, progress: bool = False,
               overwrite: bool = False, energy_log: Path | None = None) -> RunSummary:
    """Simulate ``frames`` frames and write one PNG per frame into ``out`` (None: none).

    Without output the state is still checked once at the end, so a blown-up run never
    reports success.
    """
    if frames < 0:
        raise SceneError(f"frames: got {frames}; expected a non-negative number of frames.",
                         value=frames, expected="frames >= 0")
    first, last = sim.frame + 1, sim.frame + frames
    if out is not None:
        prepare_output(out, first, last, overwrite)
        sim.build_output_programs()  # compile before the clock: the summary times frames
    log = _EnergyLog(energy_log) if energy_log is not None else None
    bar = _progress_bar(frames) if progress else None
    pending: deque[Future] = deque()
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="png") as writers:
        try:
            if log is not None and sim.frame == 0:
                log.write(sim)
            for _ in range(frames):
                sim.step()
                if log is not None:
                    log.write(sim)
                if out is not None:
                    image = sim.render()
                    path = out / frame_name(sim.frame, last)
                    pending.append(writers.submit(write_png, path, image))
                    while len(pending) > MAX_PENDING_FRAMES:
                        pending.popleft().result()
                if bar is not None:
                    bar.update(1)
            while pending:
                pending.popleft().result()
            if out is None:
                sim.check()
            sim.runtime.queue.finish()
        finally:
            if bar is not None:
                bar.close()
            if log is not None:
                log.close()
    seconds = time.perf_counter() - start
    return RunSummary(frames, sim.live_count, seconds, out)


def _progress_bar(total: int):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", file=sys.stderr, dynamic_ncols=True, leave=False)


class _EnergyLog:
    """CSV rows of frame, time, energies and angular momentum (float64, host side)."""

    def __init__(self, path: Path) -> None:
        try:
            self.file = path.open("w", encoding="utf-8")
        except OSError as exc:
            raise SceneError(f"{path}: cannot write the energy log: {exc.strerror}.",
                             path=str(path), expected="a writable file") from None
        self.file.write("frame,time,kinetic,potential,total,Lx,Ly,Lz\n")

    def write(self, sim) -> None:
        e = sim.energy_terms()
        values = [sim.time, e["kinetic"], e["potential"], e["total"], *sim.angular_momentum()]
        self.file.write(",".join([str(sim.frame), *(repr(float(v)) for v in values)]) + "\n")

    def close(self) -> None:
        self.file.close()
