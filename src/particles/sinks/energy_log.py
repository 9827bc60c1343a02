"""The energy log: CSV rows of frame, time, energies and angular momentum, every frame.

Energies come from :mod:`particles.diagnostics` (float64, host side), which needs every
force of the scene to have a potential: a scene without one is refused before anything
is created. Rows are written whole, one ``write`` and flush each, so an interrupted run
leaves whole rows; an existing file is never replaced without ``overwrite``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from particles.diagnostics import check_energy_defined
from particles.errors import SceneError
from particles.sinks.base import STATE, FrameOutput

if TYPE_CHECKING:
    from particles.simulation import Simulation

HEADER = "frame,time,kinetic,potential,total,Lx,Ly,Lz\n"


class EnergyLogSink:
    """Energies and angular momentum after every frame (and at frame 0) into ``path``."""

    needs = frozenset({STATE})
    wants_initial = True

    def __init__(self, path: Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self._file = None

    def paths(self) -> tuple[Path, ...]:
        return (self.path,)

    def claims(self, path: Path) -> bool:
        return path.resolve() == self.path.resolve()

    def check(self, sim: Simulation, first: int, last: int) -> None:
        check_energy_defined(sim.system)
        path = self.path
        if path.is_dir():
            raise SceneError(f"{path}: the energy log path is a folder; expected a file name "
                             f"(--energy-log FILE.csv).", path=str(path), expected="a file")
        if path.exists() and not self.overwrite:
            raise SceneError(
                f"{path}: already exists; expected a new file for the energy log. Pass "
                f"--overwrite (overwrite=True) to replace it, or choose another name.",
                path=str(path), expected="a new file")
        if not path.parent.is_dir():
            raise SceneError(f"{path}: its folder {path.parent} does not exist; expected an "
                             f"existing folder for the energy log.", path=str(path),
                             expected="an existing folder")

    def open(self, sim: Simulation, first: int, last: int) -> None:
        try:
            self._file = self.path.open("w", encoding="utf-8")
            self._file.write(HEADER)
            self._file.flush()
        except OSError as exc:
            raise SceneError(f"{self.path}: cannot write the energy log: {exc.strerror}.",
                             path=str(self.path), expected="a writable file") from None

    def write(self, out: FrameOutput) -> None:
        sim = out.sim
        e = sim.energy_terms()
        values = [sim.time, e["kinetic"], e["potential"], e["total"], *sim.angular_momentum()]
        self._file.write(",".join([str(out.frame), *(repr(float(v)) for v in values)]) + "\n")
        self._file.flush()

    def close(self, completed: bool) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def summary(self) -> str:
        return f"energy log in {self.path}"
