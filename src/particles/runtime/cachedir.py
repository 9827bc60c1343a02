"""The project's own cache folder, and PoCL's kernel cache inside it.

Everything the engine remembers between runs lives under one folder:
``PARTICLES_CACHE_DIR``, else ``$XDG_CACHE_HOME/particles``, else ``~/.cache/particles``.
Inside, one folder per set of OpenCL implementations the loader sees (a hash of their
ICD files and libraries: a new PoCL build, Debian's beside PyPI's, gets a folder of its
own) holds

- ``pocl/``: PoCL's kernel cache (``POCL_CACHE_DIR``, set here before PoCL starts), so
  that no entry left by another program, or by another PoCL build, is ever read;
- ``pyopencl/``: pyopencl's binary cache, for the same reason;
- ``verdicts.json``: which kernel variants and vector probes each device has passed or
  crashed on (particles.runtime.health), read and written under ``lock``.

``POCL_CACHE_DIR`` is only set while no OpenCL platform has been opened in this process
(PoCL reads it once); :func:`install` runs when particles.runtime is imported.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import os
import tempfile
from collections.abc import Iterator
from functools import cache
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not a POSIX system
    fcntl = None  # type: ignore[assignment]


def cache_root() -> Path:
    """The project's cache folder (not created here)."""
    explicit = os.environ.get("PARTICLES_CACHE_DIR", "").strip()
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(xdg) if xdg else Path.home() / ".cache") / "particles"


def _icd_files() -> list[Path]:
    """The ICD files pyopencl's loader reads (OCL_ICD_VENDORS, else the system's and
    the ones shipped with pyopencl)."""
    vendors = os.environ.get("OCL_ICD_VENDORS", "").strip()
    places: list[Path] = []
    if vendors:
        places.append(Path(vendors))
    else:
        places.append(Path("/etc/OpenCL/vendors"))
        spec = importlib.util.find_spec("pyopencl")
        if spec is not None and spec.origin:
            places.append(Path(spec.origin).parent / ".libs")
    found: list[Path] = []
    for place in places:
        if place.is_file():
            found.append(place)
        elif place.is_dir():
            found += sorted(place.glob("*.icd"))
    found += [Path(p) for p in os.environ.get("OCL_ICD_FILENAMES", "").split(":") if p]
    return found


def _identity_of(path: Path) -> str:
    try:
        st = path.stat()
        return f"{path}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        return f"{path}:absent"


@cache
def implementations_id() -> str:
    """A short hash of the OpenCL implementations the loader will see."""
    parts = []
    for icd in _icd_files():
        parts.append(_identity_of(icd))
        try:
            library = Path(icd.read_text().strip())
        except (OSError, UnicodeDecodeError):
            continue
        if not library.is_absolute():
            library = icd.parent / library
        parts.append(_identity_of(library))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def folder() -> Path:
    """This set of implementations' folder (created)."""
    path = cache_root() / f"opencl-{implementations_id()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def pocl_cache() -> Path:
    return folder() / "pocl"


def pyopencl_cache() -> Path:
    path = folder() / "pyopencl"
    path.mkdir(exist_ok=True)
    return path


_installed: list[bool] = []


def install() -> None:
    """Point PoCL's kernel cache at the project's folder, once, before PoCL starts.

    An explicit ``POCL_CACHE_DIR`` is replaced too: the verdicts are only true of the
    entries this folder holds. Where the folder cannot be made (a read-only home), PoCL
    keeps its own and kernel variants are still checked in a child process."""
    if _installed:
        return
    _installed.append(True)
    try:
        path = pocl_cache()
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    os.environ["POCL_CACHE_DIR"] = str(path)


@contextlib.contextmanager
def locked() -> Iterator[None]:
    """Hold the folder's lock (one verification at a time across processes)."""
    handle = open(folder() / "lock", "a+")
    try:
        if fcntl is not None:
            fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        handle.close()


def read_verdicts() -> dict:
    try:
        data = json.loads((folder() / "verdicts.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def write_verdicts(data: dict) -> None:
    """Replace verdicts.json atomically (a reader never sees half of it)."""
    target = folder() / "verdicts.json"
    fd, tmp = tempfile.mkstemp(prefix=".verdicts.", dir=target.parent)
    try:
        with os.fdopen(fd, "w") as out:
            json.dump(data, out, indent=0, sort_keys=True)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
