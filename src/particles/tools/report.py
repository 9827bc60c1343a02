"""What the benchmark tools share when they report: table cells and CSV rows."""

from __future__ import annotations

import csv
from dataclasses import asdict, fields
from pathlib import Path


def cell(value: float | None, fmt: str) -> str:
    """A table cell: ``value`` in ``fmt``, or a dash for a figure not measured."""
    return "—" if value is None else format(value, fmt)


def write_csv(path: str | Path, rows: list, row_class: type) -> None:
    """``rows`` (instances of the dataclass ``row_class``) as CSV, one column per field."""
    with Path(path).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, [f.name for f in fields(row_class)])
        writer.writeheader()
        for r in rows:
            writer.writerow(asdict(r))
