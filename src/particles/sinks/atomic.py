"""What every sink that writes files shares: atomic writes and the checks made before a run.

A file is written under a temporary name in its own folder, flushed to disk and renamed
over its destination (``os.replace`` is atomic on one file system), so an interrupted
run leaves either no file or the whole one, never part of it. The checks refuse, before
anything is created or simulated, a destination that exists (without ``overwrite``),
that is a folder where a file is expected (or the reverse), or that cannot be written
(found by creating and removing a probe file there, which catches read-only mounts and
permissions that ``os.access`` does not see). A failure while writing is an
:class:`~particles.errors.OutputError` naming the file and the system's reason
(:func:`output_error`).

Temporary names (``.frame_0001.png.x1y2z3w4.tmp``, ``.movie.x1y2z3w4.tmp.mp4``) follow
:func:`temporary_pattern`, so that a later run can recognise, and remove, the ones a
killed run left (:mod:`particles.sinks.lock`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from particles.errors import OutputError, ParticlesError, SceneError
from particles.messages import shown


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


#: What ``mkstemp`` puts between a temporary file's prefix and suffix.
RANDOM = r"[a-z0-9_]{8}"
#: The prefix of the probe file :func:`check_writable_folder` creates and removes.
PROBE_PREFIX = ".particles-sim-probe."
def reason(exc: OSError) -> str:
    """The system's reason for ``exc``: "No space left on device (ENOSPC)"."""
    name = errno.errorcode.get(exc.errno) if exc.errno is not None else None
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{text} ({name})" if name and name not in text else text


def output_error(path: str | os.PathLike[str], what: str, exc: OSError,
                 after: str = "") -> OutputError:
    """The error for ``exc``, met writing ``what`` into ``path`` during a run; ``after``
    says what the run kept (a sentence)."""
    message = f"{shown(path)}: cannot write {what}: {reason(exc)}."
    if after:
        message = f"{message} {after}"
    return OutputError(message, errno=exc.errno, strerror=exc.strerror, filename=str(path))


def temporary_pattern(stem: str, suffix: str) -> str:
    """A regular expression of the temporary names of a file ``stem`` + ``suffix`` (both
    regular expressions): :func:`write_atomic`'s ``.NAME.XXXXXXXX.tmp`` and
    :func:`temporary_beside`'s ``.STEM.XXXXXXXX.tmpSUFFIX``."""
    return rf"\.(?:{stem}{suffix}\.{RANDOM}\.tmp|{stem}\.{RANDOM}\.tmp{suffix})"


def temporary_pattern_of(target: Path) -> re.Pattern[str]:
    """The temporary names of the file ``target`` (compiled)."""
    return re.compile(temporary_pattern(re.escape(target.stem), re.escape(target.suffix)))


def _kept_name(tmp: Path) -> Path:
    """Where a finished file that could not be put in place is kept: its temporary name
    with ``.kept`` for ``.tmp``, which no later run takes for a stale temporary file."""
    name = tmp.name
    head, sep, tail = name.rpartition(".tmp")
    return tmp.with_name(f"{head}.kept{tail}" if sep else f"{name}.kept")


def _link_new(tmp: Path, target: Path) -> None:
    """Rename ``tmp`` to ``target`` only where nothing is there (FileExistsError else): a
    hard link refuses atomically; where the file system has none, an existence check
    stands in."""
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise
    except OSError:  # no hard links here (some network or FAT file systems)
        if os.path.lexists(target):
            raise FileExistsError(errno.EEXIST, "a file appeared there during the run",
                                  str(target)) from None
        os.replace(tmp, target)
    else:
        os.unlink(tmp)


def temporary_beside(target: Path) -> Path:
    """A new, empty, uniquely named file in ``target``'s folder that ends as ``target``
    does (libraries that write by name choose the format from the extension)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}",
                               dir=target.parent)
    os.close(fd)
    return Path(tmp)


def publish(tmp: Path, target: Path) -> None:
    """Give ``tmp`` ordinary permissions, flush it to disk and rename it over ``target``
    (a regular file or nothing: :func:`check_destination`)."""
    check_destination(target, "the file")
    os.chmod(tmp, FILE_MODE)
    _fsync(tmp)
    os.replace(tmp, target)


def publish_new(tmp: Path, target: Path, what: str) -> None:
    """:func:`publish`, but only where ``target`` does not exist: a file that appeared
    there during the run is never replaced. On such a clash the run's file is kept (as
    ``.NAME.XXXXXXXX.kept.EXT`` beside it, a name no later run removes) and the error
    names it; on any other failure it is removed."""
    try:
        os.chmod(tmp, FILE_MODE)
        _fsync(tmp)
        _link_new(tmp, target)
    except FileExistsError:
        kept = _kept_name(tmp)
        try:
            os.replace(tmp, kept)
        except OSError:
            kept = tmp
        raise SceneError(
            f"{shown(target)}: was created by something else during the run; expected a "
            f"new file for {what}, so it was left alone. This run's {what} is kept as "
            f"{shown(kept)}.", path=str(target), expected="a new file") from None
    except BaseException:
        _unlink_quietly(tmp)
        raise


def write_atomic(target: str | os.PathLike[str], write: Callable[[BinaryIO], None], *,
                 replace: bool = True, what: str = "the file") -> None:
    """Write ``target`` whole through ``write(file)`` (a binary file open for writing).

    ``replace=False``: never over an existing file (FileExistsError, and no file left).
    A destination that is not a regular file is refused first (:func:`check_destination`,
    a SceneError naming ``what``)."""
    target = Path(target)
    check_destination(target, what)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)
            write(f)
            f.flush()
            os.fsync(f.fileno())
        if replace:
            os.replace(tmp, target)
        else:
            _link_new(Path(tmp), target)
    except BaseException:
        _unlink_quietly(tmp)
        raise


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str], *, replace: bool = True) -> Iterator[Path]:
    """A temporary path beside ``target`` (same extension) for a library that writes a
    file by name; when the block ends without error the file replaces ``target`` (or,
    ``replace=False``, takes its place only where nothing is there). A destination that
    is not a regular file is refused first (:func:`check_destination`)."""
    target = Path(target)
    check_destination(target, "the file")
    tmp = temporary_beside(target)
    try:
        yield tmp
        if replace:
            publish(tmp, target)
        else:
            os.chmod(tmp, FILE_MODE)
            _fsync(tmp)
            _link_new(tmp, target)
    except BaseException:
        _unlink_quietly(tmp)
        raise


#: What a run adds to the name of a file it writes: its temporary names,
#: ``.NAME.XXXXXXXX.tmp`` or ``.STEM.XXXXXXXX.tmpSUFFIX``.
TEMPORARY_EXTRA = len("..XXXXXXXX.tmp")
#: The longest name a run writes into a folder of its own (a temporary frame such as
#: ``.frame_0001.png.XXXXXXXX.tmp``, the checkpoint's, the probe and the lock files),
#: with room for frame numbers past 9999.
LONGEST_INSIDE = 64


def _system_limit(base: Path, name: str, default: int) -> int:
    try:
        return int(os.pathconf(base, name))
    except (OSError, ValueError, AttributeError):  # not POSIX, or no such limit
        return default


def check_path_length(path: Path, what: str, *, folder: bool) -> None:
    """Refuse, before anything is made, a path the system cannot name with what a run
    writes there: over PATH_MAX (with :data:`LONGEST_INSIDE` more for a ``folder``, and
    :data:`TEMPORARY_EXTRA` for a file), or a name on the way over NAME_MAX (a file's own
    with its temporary names' extra). Without it, the first ``stat`` fails with
    ENAMETOOLONG, an error of the run (exit 1) instead of a refusal."""
    absolute = os.path.abspath(path)
    base = _nearest_existing(Path(os.path.dirname(absolute)))
    path_max = _system_limit(base, "PC_PATH_MAX", 4096)
    name_max = _system_limit(base, "PC_NAME_MAX", 255)
    length = len(os.fsencode(absolute)) + (LONGEST_INSIDE + 1 if folder else TEMPORARY_EXTRA)
    if length >= path_max:  # PATH_MAX counts the terminating NUL
        raise SceneError(
            f"{shown(path)}: the path is {len(os.fsencode(absolute)):,} bytes long (as an "
            f"absolute path), and with the names a run writes there over this system's "
            f"limit of {path_max - 1:,} (PATH_MAX) for {what}; expected a shorter path.",
            path=str(path), expected=f"a path under {path_max - 1} bytes")
    parts = Path(absolute).parts
    for i, part in enumerate(parts):
        extra = TEMPORARY_EXTRA if i == len(parts) - 1 and not folder else 0
        if len(os.fsencode(part)) + extra > name_max:
            raise SceneError(
                f"{shown(path)}: the name {shown(part)} is {len(os.fsencode(part)):,} bytes "
                f"long, over this system's limit of {name_max:,} (NAME_MAX"
                f"{', with the run' + chr(39) + 's temporary names' if extra else ''}) for "
                f"{what}; expected a shorter name.", path=str(path),
                expected=f"names of at most {name_max - extra} bytes")


def _nearest_existing(path: Path) -> Path:
    here = path.absolute()
    # os.path.exists, not Path.exists: a path over PATH_MAX does not exist either (the
    # latter raises ENAMETOOLONG).
    while not os.path.exists(here) and here != here.parent:
        here = here.parent
    return here


def check_writable_folder(folder: Path, what: str, target: Path | None = None) -> None:
    """Refuse a ``folder`` (existing or to be created) this process could not write into:
    one under a file, or whose nearest existing folder refuses a new file (checked by
    creating and removing one, :data:`PROBE_PREFIX`). ``target``: the file to be written
    there, which the message then names."""
    check_path_length(folder, what, folder=True)
    base = _nearest_existing(folder)
    named = target if target is not None else folder
    if base == folder.absolute():
        where = "" if target is None else f" (its folder, {shown(folder)})"
    else:
        where = f" (its nearest existing folder, {shown(base)})"
    if not base.is_dir():
        raise SceneError(
            f"{shown(named)}: {shown(base)} is a file, so {what} cannot be created there; "
            f"expected a path inside a folder.", path=str(named),
            expected="a path inside a folder")
    try:
        if not os.access(base, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
        fd, probe = tempfile.mkstemp(prefix=PROBE_PREFIX, dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise SceneError(
            f"{shown(named)}: cannot write {what} there: {reason(exc)}{where}; expected a "
            f"writable folder. Choose another path or change the folder's permissions.",
            path=str(named), expected="a writable folder") from None


def check_destination(path: str | os.PathLike[str], what: str, option: str | None = None
                      ) -> None:
    """Refuse a destination that is a folder, or is taken by something that is not a
    regular file (a device such as ``/dev/full``, a pipe, a socket): renaming a finished
    file over it would replace that node (as root, even a device's). The one check every
    writer makes, the command line's outputs before a run and every atomic write of the
    API (:func:`write_atomic`, :func:`atomic_path`, :func:`publish`) before it writes.
    ``option`` is how a user names it (``--video``)."""
    path = Path(path)
    check_path_length(path, what, folder=False)
    named = f" ({option})" if option else ""
    if path.is_dir():
        raise SceneError(f"{shown(path)}: is a folder; expected a file name for {what}"
                         f"{named}.", path=str(path), expected="a file")
    if path.exists() and not path.is_file():
        raise SceneError(f"{shown(path)}: is taken by something that is not a regular file; "
                         f"expected a regular file or nothing there for {what}.",
                         path=str(path), expected="a regular file or nothing")


def check_new_file(path: Path, *, overwrite: bool, what: str, option: str) -> None:
    """Refuse a destination file that is taken (without ``overwrite``), is a folder or
    not a regular file (:func:`check_destination`) or sits where nothing can be written.
    ``option`` is how a user names it (``--video``)."""
    check_destination(path, what, option)
    if path.exists() and not overwrite:
        raise SceneError(
            f"{shown(path)}: already exists; expected a new file for {what}. Pass --overwrite "
            f"(overwrite=True) to replace it, or choose another name.",
            path=str(path), expected="a new file")
    check_writable_folder(path.parent, what, path)


def put_in_place(tmp: Path, target: Path, *, overwrite: bool, what: str, lost: str) -> None:
    """The finished ``tmp`` renamed to ``target``: over it with ``overwrite``, else only
    where nothing is there (:func:`publish_new`). An OS error is an
    :class:`~particles.errors.OutputError` naming ``target`` and ending in ``lost`` ("No
    video was kept."); with ``overwrite`` the temporary file is removed on failure."""

    try:
        if overwrite:
            try:
                publish(tmp, target)
            except BaseException:
                _unlink_quietly(tmp)
                raise
        else:
            publish_new(tmp, target, what)
    except OSError as exc:
        if isinstance(exc, ParticlesError):
            raise
        raise output_error(target, what, exc, lost) from None


class OneFile:
    """What an output of one file at ``self.path`` answers the frame loop: the paths it
    writes, its folder's shared lock and its temporary files' pattern."""

    path: Path

    def paths(self) -> tuple[Path, ...]:
        return (self.path,)

    def claims(self, path: Path) -> bool:
        return path.resolve() == self.path.resolve()

    def folders(self) -> dict[Path, bool]:
        """The file's folder, locked shared (:mod:`particles.sinks.lock`)."""
        return {self.path.parent: False}

    def stale(self, name: str) -> bool:
        """Whether ``name`` is a temporary file of this output's destination."""
        return temporary_pattern_of(self.path).fullmatch(name) is not None
