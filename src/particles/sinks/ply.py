"""The PLY point cache: ``points_0001.ply`` ... into a folder, one file per frame.

Each file is binary little-endian PLY with one element, ``vertex``, one per live
particle (in the order of :attr:`Simulation.positions`), with the properties

- ``x``, ``y``, ``z`` (float32): position, scene units;
- ``vx``, ``vy``, ``vz`` (float32): velocity, scene units per unit of simulated time;
- ``id`` (int32): the particle's id (:attr:`Simulation.ids`; PLY has no 64-bit
  integers, so an id past 2**31 - 1 is refused);
- ``age`` (float32): frames since the particle's birth

(a colour scene's colours are not stored: the USD cache carries them). Written through
``plyfile`` (the ``ply`` extra), which gets the header grammar and every reader's
quirks right where hand-written code would not; the folder rules are
:mod:`particles.sinks.sequence`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from particles.errors import SimulationError
from particles.resources import require
from particles.sinks.atomic import write_atomic
from particles.sinks.base import AGES, IDS, POSITIONS, VELOCITIES, FrameOutput
from particles.sinks.sequence import NumberedFilesSink

if TYPE_CHECKING:
    from particles.scene.model import System

FEATURE = "a PLY point cache (--cache DIR --cache-format ply)"
#: The largest id a PLY file of this cache stores (its ``id`` property is int32).
MAX_ID = 2**31 - 1


def point_records(positions: np.ndarray, velocities: np.ndarray, ids: np.ndarray,
                  ages: np.ndarray) -> np.ndarray:
    """The ``vertex`` element's records (a structured array, little-endian)."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"),
              ("vz", "<f4"), ("id", "<i4"), ("age", "<f4")]
    records = np.empty(len(ids), dtype=fields)
    for i, axis in enumerate("xyz"):
        records[axis] = positions[:, i]
        records[f"v{axis}"] = velocities[:, i]
    if len(ids) and int(ids.max()) > MAX_ID:
        raise SimulationError(f"particle id {int(ids.max())} does not fit a PLY cache's int32 "
                              f"id property (at most {MAX_ID}); write a USD cache instead.")
    records["id"] = ids
    records["age"] = ages
    return records


def write_ply(path: str | Path, records: np.ndarray, *, replace: bool = True) -> None:
    """Write the records as one binary little-endian PLY, whole or not at all
    (``replace=False``: never over an existing file, FileExistsError then)."""
    from plyfile import PlyData, PlyElement

    data = PlyData([PlyElement.describe(records, "vertex")], text=False, byte_order="<",
                   comments=["written by particles-sim"])
    write_atomic(path, data.write, replace=replace)


class PlyCacheSink(NumberedFilesSink):
    """Every live particle, each frame, into ``folder/points_0001.ply`` ..."""

    needs = frozenset({POSITIONS, VELOCITIES, IDS, AGES})
    prefix = "points"
    extension = "ply"
    what = "PLY point cache"
    noun = "point cache frames"
    option = "--cache DIR"

    def __init__(self, folder: Path, *, overwrite: bool = False) -> None:
        require("plyfile", "ply", FEATURE)
        super().__init__(folder, overwrite=overwrite)

    def check(self, system: System, first: int, last: int) -> None:
        require("plyfile", "ply", FEATURE)
        super().check(system, first, last)

    def payload(self, out: FrameOutput) -> np.ndarray:
        snap = out.snapshot
        return point_records(snap.positions, snap.velocities, snap.ids, snap.ages)

    def encode(self, path: Path, payload: np.ndarray) -> None:
        write_ply(path, payload, replace=self.overwrite)
