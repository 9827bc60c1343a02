#!/usr/bin/env python3
"""Reproduce the paper's figure 7: a thin wrapper around ``particles-sim bench``.

    python benchmarks/figure7.py [--quick] [--devices SPECS] [--frames N] ...
        [--csv PATH] [--out-md docs/benchmarks.md] [--chart docs/figure7.png]

takes exactly the options of ``particles-sim bench`` (see ``--help``); the work is
done by :mod:`particles.tools.bench`. Run from a checkout without installing with
``PYTHONPATH=src python benchmarks/figure7.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

try:
    from particles import bench
except ImportError:  # a checkout that is not installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from particles import bench


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="figure7.py", description=__doc__.splitlines()[0])
    bench.configure(parser)
    args = parser.parse_args(argv)
    from particles.errors import ParticlesError

    try:
        return bench.main(args)
    except ParticlesError as exc:
        print(f"figure7.py: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1


if __name__ == "__main__":
    sys.exit(main())
