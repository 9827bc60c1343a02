"""Time the engine of two checkouts against each other, alternated, on this machine.

    python benchmarks/compare_checkouts.py BEFORE_DIR AFTER_DIR [--rounds N]

Each measurement runs in a fresh process with ``PYTHONPATH=<checkout>/src`` (the same
Python and packages for both), before and after alternating round by round so that both
see the same load; each process keeps its best of a few runs, and the table gives the
median over rounds. Measured: simple-gravity from an empty scene (500 frames, no
output), simple-gravity grown for 10,000 frames (100 frames), two-forces (100 frames)
and one two-forces render at 1024 x 1024. ``git worktree add /tmp/before <commit>``
makes a checkout of an earlier commit.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

CHILD = r'''
import dataclasses, json, sys, time
import particles
from particles.simulation import Simulation

root, which = sys.argv[1], sys.argv[2]


def fps(sim, frames, runs):
    best = 0.0
    for _ in range(runs):
        sim.runtime.queue.finish()
        t = time.perf_counter()
        sim.step(frames)
        sim.runtime.queue.finish()
        best = max(best, frames / (time.perf_counter() - t))
    return best


scene = lambda name: particles.load(f"{root}/systems/{name}.psys")
if which == "simple-gravity fps":
    value = max(fps(Simulation(scene("simple-gravity")), 500, 1) for _ in range(3))
elif which == "simple-gravity grown fps":
    sim = Simulation(scene("simple-gravity"))
    sim.step(10000)
    value = fps(sim, 100, 5)
elif which == "two-forces fps":
    value = fps(Simulation(scene("two-forces")), 100, 3)
else:
    s = scene("two-forces")
    sim = Simulation(dataclasses.replace(s, render=dataclasses.replace(s.render,
                                                                     resolution=(1024, 1024))))
    sim.render()
    times = []
    for _ in range(5):
        sim.runtime.queue.finish()
        t = time.perf_counter()
        sim.render()
        sim.runtime.queue.finish()
        times.append(time.perf_counter() - t)
    value = min(times) * 1e3
print("RESULT", json.dumps(value))
'''

MEASURES = ("simple-gravity fps", "simple-gravity grown fps", "two-forces fps",
            "two-forces render ms")


def measure(root: str, which: str) -> float:
    result = subprocess.run([sys.executable, "-c", CHILD, root, which], capture_output=True,
                            text=True, env={"PYTHONPATH": f"{root}/src", "PATH": "/usr/bin:/bin"},
                            timeout=1800)
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    if not lines:
        raise SystemExit(f"{root}: {which} failed:\n{result.stderr[-2000:]}")
    return float(json.loads(lines[0][7:]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    values: dict[tuple[str, str], list[float]] = {}
    for which in MEASURES:
        for rnd in range(args.rounds):
            for label, root in (("before", args.before), ("after", args.after)):
                v = measure(root, which)
                values.setdefault((which, label), []).append(v)
                print(f"[{which}] round {rnd + 1} {label}: {v:.4g}", file=sys.stderr)
    print("| measure | before | after | after / before |")
    print("|---|---|---|---|")
    for which in MEASURES:
        b = statistics.median(values[(which, "before")])
        a = statistics.median(values[(which, "after")])
        print(f"| {which} | {b:.4g} | {a:.4g} | {a / b:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
