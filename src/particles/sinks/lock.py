"""One run per output folder: a lock file, held for the run, in every folder it writes.

A run takes :data:`LOCK_NAME` (``.particles-sim.lock``) in each folder it writes into,
through ``flock`` on an open descriptor, so that the operating system releases it
however the run ends (SIGKILL included), before it touches anything there (its
``--overwrite`` clean-up included):

- *exclusively* in a folder of numbered files (frames, a PLY cache): no other run writes
  into it meanwhile, and a second run is refused, naming the folder;
- *shared* in the folder of a single file (a video, a USD cache, an energy log): runs
  writing different files into one folder may go on together, but not beside a run
  writing frames there.

A folder one run asks for both ways is locked exclusively. The lock file is removed by
the last run holding it, when no other run holds it (an upgrade to an exclusive lock
that does not wait tells); a run that finds the file it locked no longer at its path
(removed meanwhile) locks the new one. While a run holds a folder alone it removes the
temporary files its own outputs would write that a killed run left there
(:func:`remove_stale`), only those older than itself.
"""

from __future__ import annotations

import errno
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from particles.errors import SceneError
from particles.sinks.atomic import FILE_MODE, PROBE_PREFIX, RANDOM, reason, shown

try:
    import fcntl
except ImportError:  # not POSIX: no locks (documented)
    fcntl = None  # type: ignore[assignment]

#: The lock file of an output folder.
LOCK_NAME = ".particles-sim.lock"
#: How long a run waits for a lock that another run holds only for a moment (a shared
#: run's clean-up) before it is refused.
WAIT_SECONDS = 1.0

_PROBE = re.compile(f"{re.escape(PROBE_PREFIX)}{RANDOM}")


def _same_file(fd: int, path: Path) -> bool:
    try:
        there = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    here = os.fstat(fd)
    return (there.st_dev, there.st_ino) == (here.st_dev, here.st_ino)


def _holder(path: Path) -> str:
    try:
        with open(path, encoding="ascii", errors="replace") as f:
            pid = f.read(32).strip()
    except OSError:
        pid = ""
    return f"another particles-sim run (process {pid})" if pid.isdigit() else \
        "another particles-sim run"


def _open(path: Path) -> int:
    flags = os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0)
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | flags, FILE_MODE)
    except PermissionError:  # someone else's lock file in a shared folder: reading will do
        return os.open(path, os.O_RDONLY | flags)


class FolderLocks:
    """The locks of one run's output folders (:meth:`acquire`, :meth:`share`,
    :meth:`release`)."""

    def __init__(self) -> None:
        #: folder (real path) -> (descriptor, exclusive wanted, held exclusively now)
        self._held: dict[Path, list] = {}
        self._created: list[Path] = []

    # -- taking ----------------------------------------------------------------------

    def acquire(self, wanted: Mapping[Path, bool]) -> None:
        """Lock every folder of ``wanted`` (folder -> exclusive), creating the missing
        ones; a folder held by another run is a :class:`SceneError` naming it (and the
        folders created here are removed again)."""
        if fcntl is None:
            return
        merged: dict[Path, bool] = {}
        try:
            for folder, exclusive in wanted.items():
                key = self._made(Path(folder))
                merged[key] = merged.get(key, False) or exclusive
            for folder in sorted(merged):
                fd, alone = self._lock(folder, merged[folder])
                self._held[folder] = [fd, merged[folder], alone]
        except BaseException:
            self.release()
            self.remove_created()
            raise

    def _made(self, folder: Path) -> Path:
        missing = []
        here = folder.absolute()
        while not here.exists() and here != here.parent:
            missing.append(here)
            here = here.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SceneError(f"{shown(folder)}: cannot create the folder: {reason(exc)}; "
                             f"expected a writable folder.", path=str(folder),
                             expected="a writable folder") from None
        self._created += reversed(missing)
        return Path(os.path.realpath(folder))

    def _lock(self, folder: Path, exclusive: bool) -> tuple[int, bool]:
        """A descriptor of ``folder``'s lock file, locked (exclusively when ``exclusive``;
        else exclusively if nobody else holds it, for the clean-up, see :meth:`share`),
        and whether it is held exclusively."""
        path = folder / LOCK_NAME
        deadline = time.monotonic() + WAIT_SECONDS
        while True:
            try:
                fd = _open(path)
            except OSError as exc:
                raise SceneError(
                    f"{shown(folder)}: cannot create the lock file {LOCK_NAME} there: "
                    f"{reason(exc)}; expected a writable folder.", path=str(folder),
                    expected="a writable folder") from None
            try:
                alone = _try(fd, fcntl.LOCK_EX)
                if not alone and (exclusive or not _try(fd, fcntl.LOCK_SH)):
                    if time.monotonic() < deadline:
                        os.close(fd)
                        time.sleep(0.05)
                        continue
                    raise SceneError(
                        f"{shown(folder)}: {_holder(path)} is writing into this folder; "
                        f"expected a folder no other run writes into ({LOCK_NAME} there is "
                        f"held). Wait for that run to end, or choose another folder.",
                        path=str(folder), expected="a folder no other run is writing into")
                if _same_file(fd, path):
                    if exclusive:
                        _note_pid(fd)
                    return fd, alone
            except BaseException:
                os.close(fd)
                raise
            os.close(fd)  # its last holder removed it meanwhile: lock the new one

    def share(self) -> None:
        """Turn the exclusive locks taken only for the clean-up into shared ones."""
        for folder, held in self._held.items():
            fd, exclusive, alone = held
            if alone and not exclusive:
                held[2] = False
                if not _try(fd, fcntl.LOCK_SH):  # another run took it in between
                    raise SceneError(
                        f"{shown(folder)}: {_holder(folder / LOCK_NAME)} took this folder; "
                        f"expected a folder no other run writes frames into.",
                        path=str(folder), expected="a folder no other run is writing into")

    def alone_in(self) -> list[Path]:
        """The folders this run holds exclusively now (real paths)."""
        return [folder for folder, (_, _, alone) in self._held.items() if alone]

    # -- giving back -----------------------------------------------------------------

    def remove_created(self) -> None:
        """Remove the folders :meth:`acquire` created, the deepest first, where they are
        still empty (after :meth:`release`): a run refused or stopped before it wrote
        anything leaves nothing it made. A folder holding anything is left as it is."""
        created, self._created = self._created, []
        for folder in reversed(created):
            try:
                folder.rmdir()
            except OSError:
                pass

    def release(self) -> None:
        """Unlock every folder, removing the lock file where no other run holds it."""
        held, self._held = self._held, {}
        for folder, (fd, _, _) in held.items():
            try:
                if _try(fd, fcntl.LOCK_EX) and _same_file(fd, folder / LOCK_NAME):
                    os.unlink(folder / LOCK_NAME)
            except (OSError, SceneError):
                pass
            finally:
                os.close(fd)


def _try(fd: int, how: int) -> bool:
    try:
        fcntl.flock(fd, how | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return False
        raise SceneError(f"cannot lock an output folder: {reason(exc)}; expected a file "
                         f"system with flock locks.", expected="flock locks") from None
    return True


def _note_pid(fd: int) -> None:
    """Write this process's id into the lock file (for the message of a refused run)."""
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    except OSError:  # a read-only descriptor (someone else's file): no id then
        pass


def remove_stale(folder: Path, stale: Iterable[Callable[[str], bool]], before: float
                 ) -> list[Path]:
    """Remove the regular files in ``folder`` that one of ``stale`` takes for its
    temporary files (or that are probe files of this package), last modified before
    ``before`` (a ``time.time()``); the removed paths. Only for a folder held alone."""
    tests = [*stale, _PROBE.fullmatch]
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(".") or not any(test(entry.name) for test in tests):
            continue
        try:
            info = entry.stat(follow_symlinks=False)
            if entry.is_file(follow_symlinks=False) and info.st_mtime < before:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed
