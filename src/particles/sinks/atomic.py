"""What every sink that writes files shares: atomic writes and the checks made before a run.

A file is written under a temporary name in its own folder, flushed to disk and renamed
over its destination (``os.replace`` is atomic on one file system), so an interrupted
run leaves either no file or the whole one, never part of it. The checks refuse, before
anything is created or simulated, a destination that exists (without ``overwrite``),
that is a folder where a file is expected (or the reverse), or that cannot be written.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from particles.errors import SceneError


def _read_umask() -> int:
    # The only way to read the umask is to set it; done once, at import.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()
#: Permissions of a written file: the ordinary ones (mkstemp makes files private).
FILE_MODE = 0o666 & ~_UMASK


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _unlink_quietly(path: str | os.PathLike[str]) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def temporary_beside(target: Path) -> Path:
    """A new, empty, uniquely named file in ``target``'s folder that ends as ``target``
    does (libraries that write by name choose the format from the extension)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}",
                               dir=target.parent)
    os.close(fd)
    return Path(tmp)


def publish(tmp: Path, target: Path) -> None:
    """Give ``tmp`` ordinary permissions, flush it to disk and rename it over ``target``."""
    os.chmod(tmp, FILE_MODE)
    _fsync(tmp)
    os.replace(tmp, target)


def publish_new(tmp: Path, target: Path, what: str) -> None:
    """:func:`publish`, but only where ``target`` does not exist: a file that appeared
    there during the run is never replaced (a hard link refuses atomically; where the
    file system has none, an existence check stands in). On such a clash ``tmp`` is kept
    and the error names it; on any other failure it is removed."""
    try:
        os.chmod(tmp, FILE_MODE)
        _fsync(tmp)
        try:
            os.link(tmp, target)
        except FileExistsError:
            raise
        except OSError:  # no hard links here (some network or FAT file systems)
            if os.path.lexists(target):
                raise FileExistsError(target) from None
            os.replace(tmp, target)
        else:
            os.unlink(tmp)
    except FileExistsError:
        raise SceneError(
            f"{target}: was created by something else during the run; expected a new file "
            f"for {what}, so it was left alone. This run's {what} is kept as {tmp}.",
            path=str(target), expected="a new file") from None
    except BaseException:
        _unlink_quietly(tmp)
        raise


def write_atomic(target: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> None:
    """Write ``target`` whole through ``write(file)`` (a binary file open for writing)."""
    target = Path(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        _unlink_quietly(tmp)
        raise


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``target`` (same extension) for a library that writes a
    file by name; when the block ends without error the file replaces ``target``."""
    target = Path(target)
    tmp = temporary_beside(target)
    try:
        yield tmp
        publish(tmp, target)
    except BaseException:
        _unlink_quietly(tmp)
        raise


def _nearest_existing(path: Path) -> Path:
    here = path.absolute()
    while not here.exists() and here != here.parent:
        here = here.parent
    return here


def check_writable_folder(folder: Path, what: str) -> None:
    """Refuse a ``folder`` (existing or to be created) this process could not write into."""
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise SceneError(
            f"{folder}: {base} is a file, so {what} cannot be created there; expected a path "
            f"inside a folder.", path=str(folder), expected="a path inside a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        where = "" if base == folder.absolute() else f" (its nearest existing folder, {base})"
        raise SceneError(
            f"{folder}: cannot write {what} there: permission denied{where}; expected a "
            f"writable folder. Choose another path or change the folder's permissions.",
            path=str(folder), expected="a writable folder")


def check_new_file(path: Path, *, overwrite: bool, what: str, option: str) -> None:
    """Refuse a destination file that is taken (without ``overwrite``), is a folder or
    sits where nothing can be written. ``option`` is how a user names it (``--video``)."""
    if path.is_dir():
        raise SceneError(f"{path}: is a folder; expected a file name for {what} ({option}).",
                         path=str(path), expected="a file")
    if path.exists() and not path.is_file():
        raise SceneError(f"{path}: is taken by something that is not a file; expected a plain "
                         f"file or nothing there for {what}.", path=str(path),
                         expected="a plain file or nothing")
    if path.exists() and not overwrite:
        raise SceneError(
            f"{path}: already exists; expected a new file for {what}. Pass --overwrite "
            f"(overwrite=True) to replace it, or choose another name.",
            path=str(path), expected="a new file")
    check_writable_folder(path.parent, what)
