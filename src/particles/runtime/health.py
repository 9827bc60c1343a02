"""What a device's OpenCL compiler can be trusted with, found out in a child process.

Two checks, each made once per device, driver and kernel source and remembered in the
project's cache folder (particles.runtime.cachedir):

- **The vector probe** (kernels/probe.cl): the built-ins the kernels call on their lane
  vectors, on 512-, 256- and 128-bit vectors, against NumPy. The widest width that
  gives right answers is the device's :attr:`~particles.runtime.traits.DeviceTraits.vector_bits`,
  from which every layout choice follows (particles.runtime.tuning, the exact rasteriser's
  pixel vectors). PyPI's PoCL 3.0 on a CPU newer than its LLVM 14 (AMD Zen 4, Zen 5)
  links a kernel library of another vector ABI: its 512-bit built-ins give wrong
  results or crash the compiler, and the probe limits that device to 256 bits.
- **Every kernel variant before its first use** (:meth:`DeviceHealth.ensure`): built,
  and on PoCL compiled down to machine code for the launch shapes the engine uses, in a
  child process (particles.runtime.worker). A compiler that crashes, aborts or hangs
  takes the child down, not the run; the variant is remembered as one this device
  cannot build (:class:`VariantCrash`), and a simulation falls back to narrower vectors
  (:meth:`particles.runtime.Runtime.settle`). What the child compiled is in PoCL's and
  pyopencl's caches, where the run's own build finds it.

A run stopped by SIGINT or SIGTERM while the child compiles stops at once: the parent
waits on the child's pipe, not inside the compiler. A child that dies (a crash, a kill)
may leave a half-written PoCL cache entry: every entry it created that no passed variant
owns is removed, then or, after a SIGKILL of the whole run, at the next verification.

``PARTICLES_KERNEL_CHECK``: ``run`` (default), ``compile`` (build and compile only, the
probe's results not compared: for a compiler that targets another CPU, as in CI's
mismatch check), ``probe`` (the probe only: variants are built in the process itself, as
the test suite does for speed, tests/conftest.py), ``off`` (no child: every variant is
trusted, the probe assumed right).
``PARTICLES_BUILD_TIMEOUT``: seconds a child may take for one variant (default 900).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import ClassVar

from particles.errors import KernelBuildError
from particles.runtime import cachedir
from particles.stopping import stop_point

#: The probe's widths, widest first; below the last, kernels use scalars only.
PROBE_BITS = (512, 256, 128)
#: The limit that leaves only scalars (and 64-bit values) in the kernels' layouts.
SCALAR_BITS = 64


class LayoutWarning(UserWarning):
    """A device's kernels use narrower vectors than usual: its compiler gave wrong
    results or crashed on wider ones (the CLI prints it as one line)."""


class VariantCrash(KernelBuildError):
    """A kernel variant crashed, aborted or hung the device's compiler (in a child)."""

    def __init__(self, message: str, source: str, options: Sequence[str]) -> None:
        super().__init__(message)
        self.source = source
        self.options = tuple(options)


def check_mode() -> str:
    mode = os.environ.get("PARTICLES_KERNEL_CHECK", "run").strip().lower() or "run"
    if mode not in ("run", "compile", "probe", "off"):
        raise KernelBuildError(
            f"PARTICLES_KERNEL_CHECK={mode!r}: expected run, compile, probe or off")
    return mode


def _timeout() -> float:
    try:
        return max(1.0, float(os.environ.get("PARTICLES_BUILD_TIMEOUT", "900")))
    except ValueError:
        return 900.0


@cache
def _folder_digest(folder: str) -> str:
    """A hash of every file's name and text under ``folder`` (the kernel sources)."""
    h = hashlib.sha256()
    root = Path(folder)
    for path in sorted(root.rglob("*")):
        if path.is_file():
            h.update(str(path.relative_to(root)).encode() + b"\0")
            with contextlib.suppress(OSError):
                h.update(path.read_bytes())
    return h.hexdigest()


def _includes_digest(options: Sequence[str]) -> str:
    return "".join(_folder_digest(o[2:]) for o in options if o.startswith("-I"))


def _signal_name(code: int) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return signal.Signals(-code).name
        return f"signal {-code}"
    return f"exit code {code}"


class _Child:
    """One worker process on one device, started on first use."""

    def __init__(self, hello: dict, shapes: frozenset[str] = frozenset()) -> None:
        package = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        #: The launch shapes PoCL compiles machine code for (read once by PoCL).
        self.shapes = shapes
        env["POCL_BINARY_SPECIALIZE_WG"] = ",".join(sorted(shapes))
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (package, env.get("PYTHONPATH", "")) if p)
        # The compiler's messages go to a file: a pipe that fills up would stall it.
        self.errors = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "particles.runtime.worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.errors,
            env=env, text=True, bufsize=1)
        answer = self.ask(hello, timeout=120.0)
        if answer is None or not answer.get("ready"):
            raise KernelBuildError(f"the kernel build process did not start: "
                                   f"{self.stderr_tail() or 'no message'}")

    def ask(self, request: dict, timeout: float) -> dict | None:
        """The child's answer, or None when it died or ran out of time (it is then
        killed). A stop requested by a signal is raised at once."""

        try:
            self.process.stdin.write(json.dumps(request) + "\n")
            self.process.stdin.flush()
        except (BrokenPipeError, OSError):
            return None
        deadline = time.monotonic() + timeout
        out = self.process.stdout
        try:
            while True:
                stop_point()
                left = deadline - time.monotonic()
                if left <= 0:
                    self.kill()
                    self.timed_out = True
                    return None
                ready, _, _ = select.select([out], [], [], min(0.1, left))
                if ready:
                    line = out.readline()
                    if not line:
                        self.process.wait()
                        return None
                    return json.loads(line)
        except BaseException:
            self.kill()
            raise

    timed_out = False

    def alive(self) -> bool:
        return self.process.poll() is None

    def stderr_tail(self) -> str:
        """The end of what the child printed on stderr (an LLVM ERROR line, say)."""
        with contextlib.suppress(OSError, ValueError):
            self.errors.seek(0)
            text = self.errors.read().decode(errors="replace")
            return " ".join(text.split())[-600:]
        return ""

    def kill(self) -> None:
        with contextlib.suppress(OSError):
            self.process.kill()
        with contextlib.suppress(OSError, subprocess.TimeoutExpired):
            self.process.wait(timeout=5)
        self._close_pipes()

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.process.stdin.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.kill()
        self._close_pipes()

    def _close_pipes(self) -> None:
        for pipe in (self.process.stdin, self.process.stdout, self.errors):
            with contextlib.suppress(OSError, ValueError):
                pipe.close()


class DeviceHealth:
    """The checks of one device, shared by every :class:`~particles.runtime.Runtime`
    on it in this process (:meth:`of`): one child process per device at most."""

    _shared: ClassVar[dict[tuple, DeviceHealth]] = {}

    @classmethod
    def of(cls, traits, index: int = 0) -> DeviceHealth:
        key = (traits.platform, traits.platform_version, traits.name, traits.driver,
               traits.device_version, index)
        if key not in cls._shared:
            cls._shared[key] = cls(traits, index)
        return cls._shared[key]

    def __init__(self, traits, index: int = 0) -> None:
        self.traits = traits
        self.hello = {"platform": traits.platform, "platform_version": traits.platform_version,
                      "device": traits.name, "index": index}
        self.identity = "|".join((traits.platform_version, traits.name, traits.driver,
                                  traits.device_version))
        self._child: _Child | None = None
        self._verdicts: dict = {}
        self._passed: set[str] = set()
        self._bits: dict[tuple, int | None] = {}
        self._atexit = False

    # -- remembered verdicts ------------------------------------------------------------

    def _key(self, *parts: object) -> str:
        text = json.dumps([self.identity, *parts], default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _remembered(self, key: str) -> dict | None:
        if key in self._verdicts:
            return self._verdicts[key]
        self._verdicts = cachedir.read_verdicts()
        return self._verdicts.get(key)

    # -- the child ----------------------------------------------------------------------

    def _ask(self, request: dict, what: str) -> dict | None:
        shapes = frozenset({f"{request['work_group']}-1-1-goffs0-smallgrid"})
        for _ in range(2):
            answer = self._ask_once(request, what, shapes)
            if answer.get("kind") != "shapes":
                return answer
            # Its kernels require other work-group shapes: a child started for them.
            shapes = shapes | set(answer["shapes"])
        return answer

    def _ask_once(self, request: dict, what: str, shapes: frozenset[str]) -> dict:
        if self._child is not None and (not self._child.alive() or
                                        not shapes <= self._child.shapes):
            self._child.close()
            self._child = None
        if self._child is None:
            if not self._atexit:
                atexit.register(self.close)
                self._atexit = True
            self._child = _Child(self.hello, shapes)
        answer = self._child.ask(request, _timeout())
        if answer is None:
            child, self._child = self._child, None
            tail = child.stderr_tail()
            child.kill()
            why = ("did not finish within PARTICLES_BUILD_TIMEOUT="
                   f"{_timeout():g} s" if child.timed_out
                   else f"crashed ({_signal_name(child.process.returncode)})")
            return {"ok": False, "kind": "crash", "why": why,
                    "error": f"the OpenCL compiler {why} building {what}"
                             + (f": {tail}" if tail else "")}
        return answer

    def _verify(self, key: str, request: dict, what: str) -> dict:
        """Ask the child, under the cache's lock, and remember the answer."""
        with cachedir.locked():
            self._verdicts = cachedir.read_verdicts()
            if key in self._verdicts:
                return self._verdicts[key]
            _clean_debris(self._verdicts)
            before = set(_entries())
            self._verdicts["pending"] = {"before": sorted(before)}
            cachedir.write_verdicts(self._verdicts)
            answer: dict | None = None
            try:
                answer = self._ask(request, what)
                if answer.get("kind") == "cache":
                    # An entry PoCL cannot read back (left by a crash of another build):
                    # removed, then built afresh by a new child.
                    _remove(answer.get("entries", []))
                    if self._child is not None:
                        self._child.close()
                        self._child = None
                    answer = self._ask(request, what)
                    if answer.get("kind") == "cache":
                        # Built afresh and still no kernels: the compiler's own failure
                        # (PoCL 3.0 does this with a kernel library of the wrong ABI).
                        why = "built a program with no kernels"
                        answer = {"ok": False, "kind": "crash", "why": why,
                                  "error": f"the OpenCL compiler {why} building {what}"}
            finally:
                entries = set(_entries())
                verdict = None
                if answer is not None and answer.get("ok"):
                    made = sorted(entries - before)
                    verdict = {"ok": True, "what": what, "entries": made,
                               "files": _files(made), "wrong": answer.get("wrong", [])}
                elif answer is not None and answer.get("kind") == "crash":
                    verdict = {"ok": False, "crash": True, "what": what,
                               "why": answer["why"], "error": answer["error"]}
                self._verdicts.pop("pending", None)
                if verdict is None or not verdict["ok"]:
                    # Whatever the failed or stopped child created is debris.
                    _remove(entries - before - _owned(self._verdicts))
                if verdict is not None:
                    self._verdicts[key] = verdict
                cachedir.write_verdicts(self._verdicts)
        if answer is not None and not answer.get("ok") and answer.get("kind") != "crash":
            # A real build error (the source's fault or the driver's message): not
            # remembered, reported with the log.
            return {"ok": False, "crash": False, "what": what, "error": answer.get("error")}
        return self._verdicts[key]

    def close(self) -> None:
        if self._child is not None:
            self._child.close()
            self._child = None

    # -- the two checks -----------------------------------------------------------------

    def vector_bits(self, options: Sequence[str], work_group: int) -> int | None:
        """The widest vector the device computes right (None: every width tested), by
        the probe launched in work-groups of ``work_group``."""
        mode = check_mode()
        if mode == "off":
            return None
        mode = "run" if mode == "probe" else mode
        memo = (mode, tuple(options), work_group)
        if memo not in self._bits:
            self._bits[memo] = self._probe(mode, options, work_group)
        return self._bits[memo]

    def _probe(self, mode: str, options: Sequence[str], work_group: int) -> int | None:
        from particles.runtime.programs import kernel_dir

        text = (kernel_dir() / "probe.cl").read_text()
        double = bool(self.traits.fp64)
        wrong_at: list[str] = []
        for bits in PROBE_BITS:
            opts = [*options, f"-DPROBE_BITS={bits}", *(["-DPROBE_DOUBLE"] if double else [])]
            key = self._key("probe", mode, text, opts, work_group)
            verdict = self._remembered(key)
            if verdict is None:
                verdict = self._verify(key, {"op": "probe", "source": text, "options": opts,
                                             "bits": bits, "double": double,
                                             "run": mode == "run",
                                             "work_group": work_group,
                                             "cache_dir": str(cachedir.pyopencl_cache())},
                                       f"the {bits}-bit vector probe")
            if verdict.get("ok") and not verdict.get("wrong"):
                limit = None if bits == PROBE_BITS[0] else bits
                if wrong_at:
                    warnings.warn(LayoutWarning(
                        f"{self.describe()}: {'; '.join(wrong_at)}; its kernels use "
                        f"vectors of at most {bits} bits (a known bug of PoCL before "
                        "5.0 on CPUs newer than its LLVM; Debian's pocl-opencl-icd or "
                        "PoCL 5 has the wide layouts)"), stacklevel=2)
                return limit
            if verdict.get("ok"):
                wrong_at.append(f"{bits}-bit vector built-ins give wrong results "
                                f"({', '.join(verdict['wrong'][:4])})")
            elif verdict.get("crash"):
                wrong_at.append(f"its {bits}-bit vector probe: the compiler {verdict['why']}")
            else:  # the probe's own source is wrong for this device: said loudly
                raise KernelBuildError(f"the {bits}-bit vector probe does not build on "
                                       f"{self.describe()}:\n{verdict.get('error')}")
        warnings.warn(LayoutWarning(f"{self.describe()}: {'; '.join(wrong_at)}; its kernels "
                                    "use scalars only"), stacklevel=2)
        return SCALAR_BITS

    def ensure(self, source: str, text: str, options: Sequence[str], work_group: int) -> None:
        """Check the variant ``source`` + ``options`` in a child before its first use
        here; raise :class:`VariantCrash` if it crashes the compiler, or
        :class:`KernelBuildError` with the compiler's log if it does not build."""
        mode = check_mode()
        if mode in ("off", "probe"):
            return
        key = self._key("build", mode, source, text, _includes_digest(options),
                        list(options), work_group)
        if key in self._passed:
            return
        verdict = self._remembered(key)
        if verdict is not None and verdict.get("ok") and not _intact(verdict):
            # A file of its cache entries is gone or changed size (a crash or a full
            # disk while PoCL wrote it, a hand-edited cache): checked and built afresh.
            self.forget(source, text, options, work_group)
            verdict = None
        if verdict is None:
            verdict = self._verify(key, {"op": "build", "source": text, "options": list(options),
                                         "work_group": work_group, "run": mode == "run",
                                         "cache_dir": str(cachedir.pyopencl_cache())},
                                   f"{source} ({_layout_words(options)})")
        if verdict.get("ok"):
            self._passed.add(key)
            return
        if verdict.get("crash"):
            raise VariantCrash(f"{verdict['error']} on {self.describe()}", source, options)
        raise KernelBuildError(f"building {source} with {' '.join(options)} failed on "
                               f"{self.describe()}:\n{verdict.get('error')}")

    def forget(self, source: str, text: str, options: Sequence[str], work_group: int) -> None:
        """Drop a variant's verdict and its cache entries (the run's own build found
        the entry unreadable): it is checked and built afresh."""
        key = self._key("build", check_mode(), source, text, _includes_digest(options),
                        list(options), work_group)
        self._passed.discard(key)
        with cachedir.locked():
            self._verdicts = cachedir.read_verdicts()
            verdict = self._verdicts.pop(key, None)
            if verdict:
                _remove(verdict.get("entries", []))
            cachedir.write_verdicts(self._verdicts)

    def describe(self) -> str:
        t = self.traits
        compiler = f", {t.compiler}" if t.compiler else ""
        return f"{t.name} ({t.platform} {t.driver}{compiler})"


def _layout_words(options: Sequence[str]) -> str:
    layout = [o[2:] for o in options
              if o.startswith(("-DLANES=", "-DPIXEL_VEC=", "-DPAIR_VW=", "-DPAIR_VARIANT="))]
    return ", ".join(layout) or "no vector layout"


def _entries() -> list[str]:
    from particles.runtime.worker import cache_entries

    return list(cache_entries())


def _files(entries: Sequence[str]) -> dict[str, int]:
    """The files of PoCL cache ``entries`` and their sizes (PoCL's own ``last_accessed``
    stamp left out: it changes on every use)."""
    root = os.environ.get("POCL_CACHE_DIR")
    out: dict[str, int] = {}
    if not root:
        return out
    for entry in entries:
        base = Path(root) / entry
        for path in base.rglob("*"):
            if path.is_file() and path.name != "last_accessed" and \
                    not path.name.startswith("tempfile"):
                with contextlib.suppress(OSError):
                    out[str(path.relative_to(root))] = path.stat().st_size
    return out


def _intact(verdict: dict) -> bool:
    """Whether every file a passed variant left in PoCL's cache is still there, whole."""
    root = os.environ.get("POCL_CACHE_DIR")
    if not root:
        return True
    for name, size in verdict.get("files", {}).items():
        try:
            if os.stat(os.path.join(root, name)).st_size != size:
                return False
        except OSError:
            return False
    return True


def _owned(verdicts: dict) -> set[str]:
    return {e for v in verdicts.values() if isinstance(v, dict) and v.get("ok")
            for e in v.get("entries", [])}


def _remove(entries) -> None:
    root = os.environ.get("POCL_CACHE_DIR")
    if not root:
        return
    for entry in entries:
        shutil.rmtree(Path(root) / entry, ignore_errors=True)


def _clean_debris(verdicts: dict) -> None:
    """A verification still pending here was cut short (its run was killed): whatever it
    may have written and no passed variant owns is removed."""
    pending = verdicts.pop("pending", None)
    if isinstance(pending, dict):
        before = set(pending.get("before", []))
        _remove(set(_entries()) - before - _owned(verdicts))
