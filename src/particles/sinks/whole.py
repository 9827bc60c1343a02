"""One file for a whole run (a video, a USD cache), in place only when the run ends well.

Shared by :mod:`particles.sinks.video` and :mod:`particles.sinks.usd`. The file is
written under a temporary name in its destination's folder (``.points.x1y2.tmp.usdc``:
hidden, and ending as the destination does, since encoders choose the format from the
extension) and renamed into place when the run reaches its last frame; a run that stops
early (an error, Ctrl-C) removes it, so the destination never holds half a file. An
existing destination is refused before anything is created (and never replaced, even
if it appears during the run) unless ``overwrite`` is given. A failure to put it in
place (a full disk when it is flushed, an I/O error) is an
:class:`~particles.errors.OutputError` naming it, and leaves no temporary file.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from particles.errors import ParticlesError, SceneError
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
from particles.sinks.base import FrameOutput

if TYPE_CHECKING:
    from particles.scene.model import System


class WholeFileSink(OneFile):
    """One file, ``path``, for the whole run.

    Subclasses set :attr:`needs`, :attr:`what` (what the file is, for messages),
    :attr:`option` (how a user names it) and :attr:`suffixes` (the extensions accepted,
    lower case), and define :meth:`start` (begin writing the temporary file),
    :meth:`write`, :meth:`finish` (complete it; the run ended well) and :meth:`abort`
    (stop writing; the file is removed after). :meth:`abort` may follow a failed
    :meth:`start` or :meth:`finish`, so it must cope with a half-built writer."""

    needs: frozenset[str] = frozenset()
    wants_initial = False
    what = "the file"
    #: A few words for the run's summary line, before the path ("video").
    label = "file"
    option = "--out"
    suffixes: tuple[str, ...] = ()

    def __init__(self, path: Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self._tmp: Path | None = None
        self._published = False
        self._check_suffix()

    def _check_suffix(self) -> None:
        path = self.path
        if path.suffix.lower() not in self.suffixes:
            raise SceneError(
                f"{shown(path)}: {self.what} ({self.option}) must end in "
                f"{' or '.join(self.suffixes)}; got {path.suffix or 'no extension'}.",
                path=str(path), value=path.suffix, expected=" or ".join(self.suffixes))

    # -- what the sink writes --------------------------------------------------------

    @property
    def temporary(self) -> Path | None:
        """The file being written now (None outside a run)."""
        return self._tmp

    # -- the protocol ----------------------------------------------------------------

    def check(self, system: System, first: int, last: int) -> None:
        path = self.path
        self._check_suffix()
        if last < first:
            raise SceneError(f"{shown(path)}: {self.what} needs at least one frame; expected "
                             f"frames >= 1.", path=str(path), expected="frames >= 1")
        check_new_file(path, overwrite=self.overwrite, what=self.what, option=self.option)

    def open(self, system: System, first: int, last: int) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = temporary_beside(self.path)
        except OSError as exc:
            raise SceneError(f"{shown(self.path)}: cannot write {self.what} there: "
                             f"{reason(exc)}; expected a writable folder.",
                             path=str(self.path), expected="a writable folder") from None
        self._published = False
        try:
            self.start(system, tmp, first, last)
        except BaseException:
            try:
                self.abort()
            finally:
                _unlink_quietly(tmp)
            raise
        self._tmp = tmp

    def close(self, completed: bool) -> None:
        tmp, self._tmp = self._tmp, None
        if tmp is None:
            return
        if completed:
            try:
                self.finish()
            except BaseException as exc:
                try:
                    self.abort()
                finally:
                    _unlink_quietly(tmp)
                if isinstance(exc, OSError) and not isinstance(exc, ParticlesError):
                    raise output_error(self.path, self.what, exc,
                                       f"No {self.label} was kept.") from None
                raise
            put_in_place(tmp, self.path, overwrite=self.overwrite, what=self.what,
                         lost=f"No {self.label} was kept.")
            self._published = True
            return
        try:
            self.abort()
        finally:
            _unlink_quietly(tmp)

    def summary(self) -> str:
        return f"{self.label} {self.path}"

    def kept(self) -> str | None:
        """What an interrupted run left: the file only if the run had ended."""
        return f"{self.label} {shown(self.path)}" if self._published else None

    # -- what subclasses define ------------------------------------------------------

    def start(self, system: System, tmp: Path, first: int, last: int) -> None:
        raise NotImplementedError

    def write(self, out: FrameOutput) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        raise NotImplementedError

    def abort(self) -> None:
        raise NotImplementedError
