"""Numbered files in a folder, one per frame (``frame_0001.png``, ``points_0001.ply``).

Shared by the frame sequences (:mod:`particles.sinks.frames`) and the PLY point cache
(:mod:`particles.sinks.ply`). Numbers are padded to four digits (ffmpeg's ``%04d``,
Blender's ``####``), more only past 9999. Each file is written atomically
(:mod:`particles.sinks.atomic`) by a small pool of writer threads, so that encoding
overlaps the simulation; an interrupted run leaves whole files only. Files an earlier
run left are never replaced without ``overwrite``; with it, the folder ends up holding
exactly this run's sequence (files of the same pattern outside it are removed when the
run starts). Other files in the folder are left alone.
"""

from __future__ import annotations

import re
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

from particles.errors import SceneError
from particles.sinks.atomic import check_writable_folder
from particles.sinks.base import FrameOutput

if TYPE_CHECKING:
    from particles.simulation import Simulation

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
    :meth:`encode` (on a writer thread: write one file whole)."""

    needs: frozenset[str] = frozenset()
    wants_initial = False
    prefix = "frame"
    extension = "png"
    what = "frames"
    option = "-o DIR"
    writers = 2

    def __init__(self, folder: Path, *, overwrite: bool = False) -> None:
        self.folder = Path(folder)
        self.overwrite = overwrite
        self._first = self._last = 0
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()
        self.pattern = re.compile(
            rf"{re.escape(self.prefix)}_(\d{{4,}})\.{re.escape(self.extension)}")

    # -- what the sink writes --------------------------------------------------------

    def name(self, number: int) -> str:
        return numbered_name(self.prefix, number, self.extension)

    def paths(self) -> tuple[Path, ...]:
        return ()

    def claims(self, path: Path) -> bool:
        if path.resolve() == self.folder.resolve():
            return True  # a file there would stand where the folder must be
        match = self.pattern.fullmatch(path.name)
        return (match is not None and path.resolve().parent == self.folder.resolve()
                and self._first <= int(match.group(1)) <= self._last)

    # -- the protocol ----------------------------------------------------------------

    def check(self, sim: Simulation, first: int, last: int) -> None:
        self._first, self._last = first, last
        out = self.folder
        if out.exists() and not out.is_dir():
            raise SceneError(
                f"{out}: the output path is a file; expected a folder for the {self.what} "
                f"({self.option}).", path=str(out), expected="a folder")
        check_writable_folder(out, f"the {self.what}")
        if not out.is_dir():
            return
        for n in range(first, last + 1):
            path = out / self.name(n)
            if path.is_dir() or (path.exists() and not path.is_file()):
                raise SceneError(
                    f"{path}: a file's name is taken by something that is not a file; "
                    f"expected a plain file or nothing there.", path=str(path),
                    expected="a plain file or nothing")
        if not self.overwrite:
            existing = {p.name for p in out.glob(f"{self.prefix}_*.{self.extension}")}
            clash = [name for n in range(first, last + 1) if (name := self.name(n)) in existing]
            if clash:
                raise SceneError(
                    f"{out}: already holds {clash[0]} from an earlier run; expected an empty "
                    f"or new folder. Pass --overwrite (overwrite=True) to replace those "
                    f"files, or choose another {self.option.split()[0]}.",
                    path=str(out), value=clash[0], expected="no existing files")

    def open(self, sim: Simulation, first: int, last: int) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SceneError(f"{self.folder}: cannot create the folder for the {self.what}: "
                             f"{exc.strerror}.", path=str(self.folder),
                             expected="a writable folder") from None
        if self.overwrite:
            # After the run the folder holds exactly its sequence: files of this
            # pattern outside it (an earlier, longer run's) go now.
            for path in self.folder.iterdir():
                match = self.pattern.fullmatch(path.name)
                if match and path.is_file() and not first <= int(match.group(1)) <= last:
                    path.unlink()
        self._pool = ThreadPoolExecutor(max_workers=self.writers,
                                        thread_name_prefix=self.extension)

    def write(self, out: FrameOutput) -> None:
        assert self._pool is not None
        path = self.folder / self.name(out.frame)
        self._pending.append(self._pool.submit(self.encode, path, self.payload(out)))
        while len(self._pending) > MAX_PENDING_FRAMES:
            self._pending.popleft().result()

    def close(self, completed: bool) -> None:
        if self._pool is None:
            return
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            self._pool.shutdown(wait=True)
            self._pool = None

    def summary(self) -> str:
        return f"{self.what} in {self.folder}"

    # -- what subclasses define ------------------------------------------------------

    def payload(self, out: FrameOutput) -> Any:
        raise NotImplementedError

    def encode(self, path: Path, payload: Any) -> None:
        raise NotImplementedError
