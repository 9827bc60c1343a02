"""The energy log: CSV rows of frame, time, energies and angular momentum, every frame.

Energies come from :mod:`particles.diagnostics` (float64, host side), computed from the
frame's :class:`~particles.snapshot.Snapshot` (positions, velocities, masses and which
particles are fixed: nothing is read back for the log alone), which needs every force
of the scene to have a potential: a scene without one is refused before anything
is created. The rows go to a hidden temporary file beside the log (``.energy.x1y2z3w4.
tmp.csv``), one whole row per ``write`` and flush, and the file is renamed into place
when the run ends: after a whole run, and also after an interrupted one (its rows then
stop at the last frame simulated), but not when writing the log itself failed (a full
disk: an :class:`~particles.errors.OutputError` naming it, and no file). So the log's
path only ever holds a whole log. The destination must be a regular file or nothing: an
existing one is never replaced without ``overwrite`` (not even one that appears during
the run), and a device or a pipe (``/dev/full``, ``/dev/stdout``) is refused. A
missing folder is created, as for every output.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from particles.diagnostics import check_energy_defined
from particles.errors import SceneError
from particles.sinks.atomic import (
    OneFile,
    _unlink_quietly,
    check_new_file,
    output_error,
    put_in_place,
    reason,
    shown,
    temporary_beside,
)
from particles.sinks.base import ENERGY, FrameOutput

if TYPE_CHECKING:
    from particles.scene.model import System

HEADER = "frame,time,kinetic,potential,total,Lx,Ly,Lz\n"


class EnergyLogSink(OneFile):
    """Energies and angular momentum after every frame (and at frame 0) into ``path``."""

    needs = ENERGY
    wants_initial = True
    what = "the energy log"
    #: A resumed run (particles.checkpoint) continues the log from the rows its
    #: checkpoint kept; the interrupted run's log at the path is then replaced.
    resumable = True
    checkpoint_key = "energy_log"

    def __init__(self, path: Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self.resume = False
        self._file = None
        self._tmp: Path | None = None
        self._frames: list[int] = []
        self._rows: list[str] = []
        #: The rows before a resumed run's first frame, from its checkpoint.
        self._resumed_rows: list[str] = []
        self._published = False
        #: The scene whose forces the potential energy is of (set by open).
        self._system: System | None = None

    def check(self, system: System, first: int, last: int) -> None:
        check_energy_defined(system)
        check_new_file(self.path, overwrite=self.overwrite or self.resume, what=self.what,
                       option="--energy-log FILE.csv")

    # -- checkpoints (particles.checkpoint) ---------------------------------------------

    def checkpoint_state(self) -> dict:
        """What a resumed run needs: the rows so far (and their frames)."""
        return {"rows": [*self._resumed_rows, *self._rows]}

    def restore_checkpoint_state(self, state: dict | None, frame: int) -> None:
        """The rows of frames up to ``frame`` from a checkpoint's ``state`` (None: the
        interrupted run kept no log, so its earlier rows cannot be had)."""
        if state is None:
            raise SceneError(
                f"{shown(self.path)}: the interrupted run wrote no energy log, so the rows of "
                f"its frames up to {frame} cannot be written; expected --energy-log only if "
                f"that run had one. Resume without it, or start the run again.",
                path=str(self.path), expected="no --energy-log")
        rows = [r for r in state.get("rows", []) if int(r.split(",", 1)[0]) <= frame]
        self._resumed_rows = rows

    def open(self, system: System, first: int, last: int) -> None:
        self._frames, self._rows, self._published = [], [], False
        self._system = system
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = temporary_beside(self.path)
        except OSError as exc:
            raise SceneError(f"{shown(self.path)}: cannot write the energy log there: "
                             f"{reason(exc)}; expected a writable folder.",
                             path=str(self.path), expected="a writable folder") from None
        try:
            self._file = self._tmp.open("w", encoding="utf-8")
            self._file.write(HEADER + "".join(self._resumed_rows))
            self._file.flush()
        except OSError as exc:
            self._discard()
            raise output_error(self.path, self.what, exc, "No energy log was kept.") from None

    def write(self, out: FrameOutput) -> None:
        snap = out.snapshot
        e = snap.energy_terms(self._system)
        values = [snap.time, e["kinetic"], e["potential"], e["total"], *snap.angular_momentum()]
        row = ",".join([str(out.frame), *(repr(float(v)) for v in values)]) + "\n"
        try:
            self._file.write(row)
            self._file.flush()
        except OSError as exc:
            self._discard()
            raise output_error(self.path, self.what, exc, "No energy log was kept.") from None
        self._frames.append(out.frame)
        self._rows.append(row)

    def close(self, completed: bool) -> None:
        if self._file is None:
            return
        file, tmp = self._file, self._tmp
        try:
            file.close()
        except OSError as exc:
            self._discard()
            raise output_error(self.path, self.what, exc, "No energy log was kept.") from None
        self._file = self._tmp = None
        if not self._frames and not self._resumed_rows:  # no row at all: no log
            _unlink_quietly(tmp)
            return
        put_in_place(tmp, self.path, overwrite=self.overwrite or self.resume, what=self.what,
                     lost="No energy log was kept.")
        self._published = True

    def _discard(self) -> None:
        """Drop the temporary file (writing the log failed)."""
        file, tmp, self._file, self._tmp = self._file, self._tmp, None, None
        if file is not None:
            try:
                file.close()
            except OSError:
                pass
        if tmp is not None:
            _unlink_quietly(tmp)

    def summary(self) -> str:
        return f"energy log in {self.path}"

    def kept(self) -> str | None:
        """What an interrupted run left, in words."""
        if not self._published:
            return None
        numbers = [int(r.split(",", 1)[0]) for r in self._resumed_rows[:1]] + self._frames
        if not numbers:
            return None
        frames = (f"frame {numbers[0]}" if numbers[0] == numbers[-1]
                  else f"frames {numbers[0]}..{numbers[-1]}")
        return f"energy log of {frames} in {shown(self.path)}"
