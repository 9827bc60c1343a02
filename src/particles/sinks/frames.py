"""PNG frames: ``frame_0001.png`` ... into a folder, encoded off the simulation's thread.

Frame names are padded to four digits (ffmpeg's ``%04d``, Blender's ``####``), more
only past 9999. Every file is written atomically (temporary name in the same folder,
then rename), so an interrupted run leaves whole frames only. Frames an earlier run
left are never replaced without ``overwrite``; with it, the folder ends up holding
exactly this run's sequence (stale frames of the same pattern are removed when the
run starts).
"""

from __future__ import annotations

import re
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

from particles.errors import SceneError
from particles.sinks.base import IMAGE, FrameOutput
from particles.sinks.png import write_png

if TYPE_CHECKING:
    from particles.simulation import Simulation

#: Frames that may wait for encoding before the simulation waits for the writers.
MAX_PENDING_FRAMES = 4
#: The names this sink writes.
FRAME_PATTERN = re.compile(r"frame_(\d{4,})\.png")


def frame_name(number: int, last: int | None = None) -> str:
    """``frame_0001.png``: zero-padded to four digits, more only past 9999 (``last`` is
    accepted for compatibility and does not change the width)."""
    return f"frame_{number:04d}.png"


class PngSink:
    """One 8-bit greyscale PNG per frame into ``folder``."""

    needs = frozenset({IMAGE})
    wants_initial = False

    def __init__(self, folder: Path, *, overwrite: bool = False) -> None:
        self.folder = Path(folder)
        self.overwrite = overwrite
        self._first = self._last = 0
        self._pool: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()

    def paths(self) -> tuple[Path, ...]:
        return ()

    def claims(self, path: Path) -> bool:
        match = FRAME_PATTERN.fullmatch(path.name)
        return (match is not None and path.resolve().parent == self.folder.resolve()
                and self._first <= int(match.group(1)) <= self._last)

    def check(self, sim: Simulation, first: int, last: int) -> None:
        self._first, self._last = first, last
        out = self.folder
        if out.exists() and not out.is_dir():
            raise SceneError(
                f"{out}: the output path is a file; expected a folder for the frames (-o DIR).",
                path=str(out), expected="a folder")
        if not out.is_dir():
            return
        for n in range(first, last + 1):
            path = out / frame_name(n)
            if path.is_dir() or (path.exists() and not path.is_file()):
                raise SceneError(
                    f"{path}: a frame's name is taken by something that is not a file; "
                    f"expected a plain file or nothing there.", path=str(path),
                    expected="a plain file or nothing")
        if not self.overwrite:
            existing = {p.name for p in out.glob("frame_*.png")}
            clash = [name for n in range(first, last + 1)
                     if (name := frame_name(n)) in existing]
            if clash:
                raise SceneError(
                    f"{out}: already holds {clash[0]} from an earlier run; expected an empty "
                    f"or new folder. Pass --overwrite (overwrite=True) to replace those "
                    f"frames, or choose another -o.",
                    path=str(out), value=clash[0], expected="no existing frames")

    def open(self, sim: Simulation, first: int, last: int) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SceneError(f"{self.folder}: cannot create the output folder: {exc.strerror}.",
                             path=str(self.folder), expected="a writable folder") from None
        if self.overwrite:
            # After the run the folder holds exactly its sequence: frames of this
            # pattern outside it (an earlier, longer run's) go now.
            for path in self.folder.iterdir():
                match = FRAME_PATTERN.fullmatch(path.name)
                if match and path.is_file() and not first <= int(match.group(1)) <= last:
                    path.unlink()
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="png")

    def write(self, out: FrameOutput) -> None:
        assert self._pool is not None and out.image is not None
        path = self.folder / frame_name(out.frame)
        self._pending.append(self._pool.submit(write_png, path, out.image))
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
        return f"frames in {self.folder}"
