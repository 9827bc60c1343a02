"""Numbered files in a folder, one per frame (``frame_0001.png``, ``points_0001.ply``).

Shared by the frame sequences (:mod:`particles.sinks.frames`) and the PLY point cache
(:mod:`particles.sinks.ply`). Numbers are padded to four digits (ffmpeg's ``%04d``,
Blender's ``####``), more only past 9999. Each file is written atomically
(:mod:`particles.sinks.atomic`) by a small pool of writer threads, so that encoding
overlaps the simulation; an interrupted run leaves whole files only. Files an earlier
run left are never replaced without ``overwrite`` (not even one that appears during the
run: a file takes its place only where none is); with it, the files this run's
sequence writes (its frames' exact names) are removed when the run starts, so that also
a run that stops early leaves none of an earlier run's among its own. Every other file
in the folder is left alone, frames past this run's last and names the numbering never
writes (``frame_00005.png``) included.

A file that cannot be written (a full disk, an I/O error) stops the run: the sink waits
for the frames in flight, removes those *after* the failed one that the writers had
already finished (so that the folder holds a sequence without a gap, this run's frames
``first`` to the one before the failure) and raises an
:class:`~particles.errors.OutputError` naming the file, the system's reason and what
was kept.
"""

from __future__ import annotations

import os
import re
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

from particles.errors import OutputError, ParticlesError, SceneError
from particles.sinks.atomic import (
    check_writable_folder,
    output_error,
    reason,
    shown,
    temporary_pattern,
)
from particles.sinks.base import FrameOutput

if TYPE_CHECKING:
    from particles.scene.model import System

#: Frames that may wait for encoding before the simulation waits for the writers.
MAX_PENDING_FRAMES = 4


def numbered_name(prefix: str, number: int, extension: str) -> str:
    """``frame_0001.png``: zero-padded to four digits, more only past 9999."""
    return f"{prefix}_{number:04d}.{extension}"


class NumberedFilesSink:
    """One file per frame, ``<prefix>_<number>.<extension>``, into ``folder``.

    Subclasses set :attr:`needs`, :attr:`prefix`, :attr:`extension`, :attr:`what` (what
    the files are, for messages) and :attr:`option` (how a user names the folder), and
    define :meth:`payload` (on the simulation's thread: what a file needs, copied) and
    :meth:`encode` (on a writer thread: write one file whole, never over an existing
    file unless :attr:`overwrite`)."""

    needs: frozenset[str] = frozenset()
    wants_initial = False
    prefix = "frame"
    extension = "png"
    what = "frames"
    #: What one file is called in the summary of an interrupted run ("frames 1..7").
    noun = "frames"
    option = "-o DIR"
    writers = 2
    #: A resumed run (particles.checkpoint) continues the sequence.
    resumable = True

    def __init__(self, folder: Path, *, overwrite: bool = False, resume: bool = False) -> None:
        self.folder = Path(folder)
        self.overwrite = overwrite
        #: Continuing an interrupted run: its files from ``first`` on are its own, redone.
        self.resume = resume
        self._first = self._last = 0
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()
        self._guard = threading.Lock()
        self._written: set[int] = set()
        self._failures: dict[int, BaseException] = {}
        self._reported = False
        self.pattern = re.compile(
            rf"{re.escape(self.prefix)}_(\d{{4,}})\.{re.escape(self.extension)}")
        self._temporaries = re.compile(temporary_pattern(
            rf"{re.escape(self.prefix)}_\d{{4,}}", rf"\.{re.escape(self.extension)}"))

    # -- what the sink writes --------------------------------------------------------

    def name(self, number: int) -> str:
        return numbered_name(self.prefix, number, self.extension)

    def number(self, name: str) -> int | None:
        """The frame whose file this sequence names ``name`` (None: none, such as
        ``frame_00005.png``, which matches the pattern but is not how frame 5 is
        written): only such names are ever taken for the sequence's own."""
        match = self.pattern.fullmatch(name)
        if match is None:
            return None
        number = int(match.group(1))
        return number if self.name(number) == name else None

    def writes(self, name: str) -> bool:
        """Whether this run's sequence (frames first .. last) writes a file ``name``."""
        number = self.number(name)
        return number is not None and self._first <= number <= self._last

    def paths(self) -> tuple[Path, ...]:
        return ()

    def claims(self, path: Path) -> bool:
        """The folder itself, and every name of the sequence in it (whatever its number:
        a longer or resumed run would write it)."""
        if path.resolve() == self.folder.resolve():
            return True  # a file there would stand where the folder must be
        return (self.number(path.name) is not None
                and path.resolve().parent == self.folder.resolve())

    def folders(self) -> dict[Path, bool]:
        """The folder, locked exclusively for the run (:mod:`particles.sinks.lock`)."""
        return {self.folder: True}

    def stale(self, name: str) -> bool:
        """Whether ``name`` is one of this sequence's temporary files."""
        return self._temporaries.fullmatch(name) is not None

    # -- the protocol ----------------------------------------------------------------

    def check(self, system: System, first: int, last: int) -> None:
        self._first, self._last = first, last
        out = self.folder
        if out.exists() and not out.is_dir():
            raise SceneError(
                f"{shown(out)}: the output path is a file; expected a folder for the "
                f"{self.what} ({self.option}).", path=str(out), expected="a folder")
        check_writable_folder(out, f"the {self.what}")
        if not out.is_dir():
            return
        taken: list[tuple[int, str]] = []
        try:
            entries = list(os.scandir(out))
        except OSError as exc:
            raise SceneError(f"{shown(out)}: cannot list the folder for the {self.what}: "
                             f"{reason(exc)}; expected a readable folder.", path=str(out),
                             expected="a readable folder") from None
        for entry in entries:
            if not self.writes(entry.name):
                continue
            if not entry.is_file():
                path = out / entry.name
                raise SceneError(
                    f"{shown(path)}: a file's name is taken by something that is not a "
                    f"regular file (a folder?); expected a regular file or nothing there.",
                    path=str(path), expected="a regular file or nothing")
            taken.append((self.number(entry.name), entry.name))
        if taken and not (self.overwrite or self.resume):
            name = min(taken)[1]
            raise SceneError(
                f"{shown(out)}: already holds {name} from an earlier run; expected an empty "
                f"or new folder. Pass --overwrite (overwrite=True) to replace those "
                f"files, or choose another {self.option.split()[0]}.",
                path=str(out), value=name, expected="no existing files")

    def open(self, system: System, first: int, last: int) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SceneError(f"{shown(self.folder)}: cannot create the folder for the "
                             f"{self.what}: {reason(exc)}.", path=str(self.folder),
                             expected="a writable folder") from None
        self._first, self._last = first, last
        self._written, self._failures, self._reported = set(), {}, False
        if self.overwrite or self.resume:
            # Exactly the names this run writes (frames first .. last, as this numbering
            # writes them) go now, so that a run that stops early leaves none of an
            # earlier run's among its own (resumed: those the interrupted run wrote after
            # its checkpoint; they are redone). Nothing else is touched: not a file this
            # run would never write (frame_00005.png, a frame past its last).
            for entry in list(os.scandir(self.folder)):
                if self.writes(entry.name) and entry.is_file():
                    try:
                        os.unlink(entry.path)
                    except FileNotFoundError:
                        pass
                    except OSError as exc:
                        raise output_error(entry.path, f"the {self.what} (removing an earlier "
                                           f"run's file, --overwrite)", exc) from None
        self._pool = ThreadPoolExecutor(max_workers=self.writers,
                                        thread_name_prefix=self.extension)

    def write(self, out: FrameOutput) -> None:
        assert self._pool is not None
        self._stop_on_failure()
        path = self.folder / self.name(out.frame)
        self._pending.append(self._pool.submit(self._write_one, out.frame, path,
                                               self.payload(out)))
        while len(self._pending) > MAX_PENDING_FRAMES:
            self._pending.popleft().result()
        self._stop_on_failure()

    def in_flight(self) -> list[Future]:
        """The frames handed over and not yet known to be on disk (their writes)."""
        return list(self._pending)

    def failed(self) -> bool:
        """Whether a frame failed to be written."""
        with self._guard:
            return bool(self._failures)

    def flush(self) -> None:
        """Wait for every frame in flight; raise the first failure (the run then stops)."""
        while self._pending:
            self._pending.popleft().result()
        self._stop_on_failure()

    def close(self, completed: bool) -> None:
        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        try:
            pool.shutdown(wait=True)  # every frame handed over is written, or failed
        finally:
            self._pending.clear()
        self._stop_on_failure()

    def summary(self) -> str:
        return f"{self.what} in {shown(self.folder)}"

    def written(self) -> tuple[int, int] | None:
        """The frames on disk, ``(first, last)`` (None: none): after :meth:`close`
        always a sequence without a gap."""
        n = self._first
        while n in self._written:
            n += 1
        return (self._first, n - 1) if n > self._first else None

    def kept(self) -> str:
        """What an interrupted run left, in words ("frames 1..7 written to out")."""
        span = self.written()
        if span is None:
            return f"no {self.noun} written to {shown(self.folder)}"
        return f"{self.noun} {span[0]}..{span[1]} written to {shown(self.folder)}"

    # -- failures --------------------------------------------------------------------

    def _write_one(self, number: int, path: Path, payload: Any) -> None:
        try:
            self.encode(path, payload)
        except BaseException as exc:
            with self._guard:
                self._failures[number] = exc
        else:
            with self._guard:
                self._written.add(number)

    def _stop_on_failure(self) -> None:
        """If a frame failed: wait for the writers, remove the frames after it and raise
        its error (once)."""
        with self._guard:
            failed = bool(self._failures) and not self._reported
        if not failed:
            return
        while self._pending:  # nothing more is handed over: the writers finish theirs
            self._pending.popleft().exception()
        with self._guard:
            self._reported = True
            number = min(self._failures)
            exc = self._failures[number]
            later = sorted(n for n in self._written if n > number)
        removed = []
        for n in later:
            try:
                os.unlink(self.folder / self.name(n))
            except FileNotFoundError:
                pass
            except OSError:
                continue
            removed.append(n)
        with self._guard:
            self._written.difference_update(removed)
        raise self._error(number, exc, removed) from None

    def _error(self, number: int, exc: BaseException, removed: list[int]) -> BaseException:
        if not isinstance(exc, OSError) or isinstance(exc, ParticlesError):
            return exc
        path = self.folder / self.name(number)
        span = self.written()
        kept = (f"{self.noun} {span[0]}..{span[1]} are in {shown(self.folder)}" if span
                else f"no {self.noun} of this run are in {shown(self.folder)}")
        gone = (f" ({self.noun} {removed[0]}..{removed[-1]}, already written, were removed "
                f"so that the sequence has no gap)" if removed else "")
        if isinstance(exc, FileExistsError):
            return OutputError(
                f"{shown(path)}: was created by something else during the run; expected a "
                f"new file for the {self.what}, so it was left alone. The run stopped at "
                f"frame {number}: {kept}{gone}.", errno=exc.errno, strerror=exc.strerror,
                filename=str(path))
        return output_error(path, f"the {self.what}", exc,
                            f"The run stopped at frame {number}: {kept}{gone}.")

    # -- what subclasses define ------------------------------------------------------

    def payload(self, out: FrameOutput) -> Any:
        raise NotImplementedError

    def encode(self, path: Path, payload: Any) -> None:
        raise NotImplementedError


__all__ = ["MAX_PENDING_FRAMES", "NumberedFilesSink", "numbered_name"]
