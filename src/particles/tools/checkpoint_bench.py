"""``particles-sim bench --checkpoints``: what a run's checkpoints cost.

Measured in this run, on each device, beside the frame they interrupt:

- **save / restore**: one checkpoint of a scene of N particles (position Verlet with
  gravity, a float32 state of 36 B a slot; and rk4 with a coloured emitter's look, 52 B
  a slot plus its birth and emitter bookkeeping) written to the temporary folder
  (``TMPDIR``: say which disk in a report) and read back into a new simulation, beside
  one simulated frame of the same scene: ms each, the save's ratio to the frame and its
  amortised share at the default interval (a checkpoint every 10 frames).
- **run**: frames a second of ``Simulation.run`` writing PNG frames with checkpoints
  every 10 frames and with none (``checkpoint_every=0``), alternated, and their ratio:
  the whole cost a user sees.

Each figure is the median of its rounds. Import-light: NumPy and pyopencl are imported
inside the functions.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from particles.runtime import Runtime
from particles.scene.loader import from_dict
from particles.simulation import Simulation
from particles.tools.report import cell, write_csv

#: Particles of the save/restore cases, and of the run comparison.
COUNTS = (65_536, 1_048_576)
RUN_COUNT = 262_144
RUN_FRAMES = 30
INTERVAL = 10


@dataclass
class CheckpointRow:
    case: str
    device: str
    particles: int
    megabytes: float
    frame_ms: float
    save_ms: float | None = None
    restore_ms: float | None = None
    ratio: float | None = None
    note: str = ""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoints", action="store_true",
                        help="time a checkpoint's save and restore beside a frame, and a run "
                             "with checkpoints beside one without (docs/benchmarks.md)")


def _scene(case: str, n: int, resolution: int = 256):

    render = {"resolution": [resolution, resolution], "center": [0.5, 0.5], "width": 2.0,
              "epsilon": 0.004, "exposure": 0.002}
    doc = {"seed": 3, "initialParticles": {"count": n},
           "forces": [{"kernel": "gravity", "strength": 0.01,
                       "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}],
           "integration": {"kernel": "verlet", "timestep": 0.01}, "render": render}
    if case == "rk4, coloured emitter":
        doc["integration"]["kernel"] = "rk4"
        doc["emitters"] = [{"particle": {"x": 0.5, "y": 0.5, "z": 0.5}, "birthRate": n / 100,
                            "initialVelocity": 0.2, "lifetime": -1, "color": "#ff8040"}]
        doc["render"]["color"] = {"by": "age", "range": [0, 50],
                                  "ramp": [[0, "#ffffff"], [1, "#ff4000"]]}
    return from_dict(doc)


def _median_ms(values: list[float]) -> float:
    return statistics.median(values) * 1e3


def bench_save_restore(runtime, folder: Path, rounds: int, counts) -> list[CheckpointRow]:

    rows = []
    for case in ("verlet, gravity", "rk4, coloured emitter"):
        for n in counts:
            system = _scene(case, n)
            sim = Simulation(system, runtime=runtime)
            sim.step(2)
            runtime.queue.finish()
            frame, save, restore = [], [], []
            path = folder / "bench.checkpoint.npz"
            size = 0
            for _ in range(rounds):
                t0 = time.perf_counter()
                sim.step()
                runtime.queue.finish()
                frame.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                size = sim.save_checkpoint(path)
                save.append(time.perf_counter() - t0)
                other = Simulation(system, runtime=runtime)
                runtime.queue.finish()
                t0 = time.perf_counter()
                other.restore_checkpoint(path)
                restore.append(time.perf_counter() - t0)
                del other
            ratio = statistics.median(s / f for s, f in zip(save, frame, strict=True))
            rows.append(CheckpointRow(case, runtime.device_name, n, size / 1e6,
                                      _median_ms(frame), _median_ms(save), _median_ms(restore),
                                      ratio, f"every {INTERVAL} frames: "
                                      f"{ratio / INTERVAL:.2f} of a frame's time a frame"))
    return rows


def bench_run(runtime, folder: Path, rounds: int, n: int = RUN_COUNT,
              frames: int = RUN_FRAMES) -> list[CheckpointRow]:

    system = _scene("verlet, gravity", n)
    times: dict[int, list[float]] = {INTERVAL: [], 0: []}
    size = 0.0
    for r in range(rounds):
        for every in (INTERVAL, 0):
            out = folder / f"run-{every}-{r}"
            sim = Simulation(system, runtime=runtime)
            sim.build_output_programs()
            t0 = time.perf_counter()
            sim.run(frames, out=out, checkpoint_every=every)
            times[every].append(time.perf_counter() - t0)
            saved = out / ".particles-sim.checkpoint.npz"
            if saved.exists():
                size = saved.stat().st_size / 1e6
            shutil.rmtree(out, ignore_errors=True)
    ratio = statistics.median(a / b for a, b in zip(times[INTERVAL], times[0], strict=True))
    rows = []
    for every in (0, INTERVAL):
        fps = frames / statistics.median(times[every])
        rows.append(CheckpointRow(
            f"run, PNG frames, checkpoint every {every}" if every else
            "run, PNG frames, no checkpoints", runtime.device_name, n,
            size if every else 0.0, 1e3 / fps, ratio=ratio if every else None,
            note=f"{fps:.1f} frames/s, {frames} frames"
                 + (f", {frames // every} checkpoints" if every else "")))
    return rows


def format_table(rows: list[CheckpointRow]) -> str:
    head = (f"{'case':<40} {'device':<26} {'particles':>10} {'MB':>7} {'frame ms':>9} "
            f"{'save ms':>8} {'restore':>8} {'ratio':>6}  note")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.case:<40} {r.device[:26]:<26} {r.particles:>10,} "
                     f"{r.megabytes:>7.1f} {r.frame_ms:>9.2f} {cell(r.save_ms, '8.1f'):>8} "
                     f"{cell(r.restore_ms, '8.1f'):>8} {cell(r.ratio, '6.2f'):>6}  {r.note}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from particles.tools.bench import bench_devices

    rounds = 3 if args.quick else 5
    counts = COUNTS[:1] if args.quick else COUNTS
    rows: list[CheckpointRow] = []
    with tempfile.TemporaryDirectory(prefix="particles-bench-") as tmp:
        for device in bench_devices(args.devices):
            runtime = Runtime(device)
            print(f"# {runtime.device_name}: checkpoints into {tmp}", file=sys.stderr)
            rows += bench_save_restore(runtime, Path(tmp), rounds, counts)
            rows += bench_run(runtime, Path(tmp), max(2, rounds - 2),
                              RUN_COUNT // (4 if args.quick else 1))
    print(format_table(rows))
    if args.csv:
        write_csv(Path(args.csv), rows, CheckpointRow)
    return 0
