"""The child process that builds a kernel variant before the engine uses it.

``python -m particles.runtime.worker`` reads one JSON request per line on stdin and
answers one JSON line on stdout (particles.runtime.health is the other end). A compiler
that crashes, aborts or hangs takes this process down, never the run: the parent sees
the pipe close (or its time run out), records the variant as one this device cannot
build, and falls back to a narrower layout.

Requests:

- ``{"op": "build", "source": TEXT, "options": [...], "work_group": N, "run": BOOL}``:
  build the program and have the driver finish compiling every kernel of it now. On
  PoCL that is the per-work-group-size machine code, which it otherwise compiles at a
  kernel's first launch, in a worker thread of the run: it is requested through the
  program's binaries for the launch shapes the engine uses (``POCL_BINARY_SPECIALIZE_WG``:
  the 1-D work-group size and each kernel's required size), and lands in PoCL's cache,
  where the run finds it. Other drivers compile at build time.
- ``{"op": "probe", "source": TEXT, "options": [...], "bits": B, "double": BOOL,
  "run": BOOL}``: build kernels/probe.cl for B-bit vectors and, with ``run``, compare
  its results with NumPy's.

Each answer carries ``entries``: the PoCL cache entries the request created or touched,
so that the parent can remove one a crash or a kill left half-written.

``PARTICLES_TEST_CRASH`` (tests only) names a ``-D`` option: a build request whose
options hold it kills this process with SIGSEGV, as a crashing compiler would.
"""

from __future__ import annotations

import json
import os
import signal
import sys


def _die_with_parent() -> None:
    """Linux: be killed when the parent dies (a run killed with SIGKILL leaves no
    compiler running behind it); the closed stdin ends us elsewhere."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def cache_entries() -> dict[str, int]:
    """PoCL's cache entries (``XX/HASH`` folders) and when each was last used."""
    root = os.environ.get("POCL_CACHE_DIR")
    out: dict[str, int] = {}
    if not root:
        return out
    try:
        firsts = list(os.scandir(root))
    except OSError:
        return out
    for first in firsts:
        if not first.is_dir(follow_symlinks=False):
            continue
        try:
            seconds = list(os.scandir(first.path))
        except OSError:
            continue
        for entry in seconds:
            if not entry.is_dir(follow_symlinks=False):
                continue
            try:
                stamp = os.stat(os.path.join(entry.path, "last_accessed")).st_mtime_ns
            except OSError:
                stamp = entry.stat(follow_symlinks=False).st_mtime_ns
            out[f"{first.name}/{entry.name}"] = stamp
    return out


def touched(before: dict[str, int]) -> list[str]:
    """The entries created or used since ``before``."""
    return sorted(k for k, v in cache_entries().items() if before.get(k) != v)


class Worker:
    def __init__(self, platform: str, platform_version: str, device: str, index: int) -> None:
        import pyopencl as cl

        self.cl = cl
        matches = [d for p in cl.get_platforms()
                   if p.name.strip() == platform and p.version.strip() == platform_version
                   for d in p.get_devices() if d.name.strip() == device]
        if not matches:
            raise SystemExit(f"device {device!r} of {platform!r} not found")
        self.device = matches[min(index, len(matches) - 1)]
        self.is_pocl = "portable computing language" in platform.lower()
        self.context = cl.Context([self.device])

    def build(self, request: dict) -> dict:
        answer, _ = self._build(request)
        return answer

    def _build(self, request: dict):
        cl = self.cl
        crash = os.environ.get("PARTICLES_TEST_CRASH")
        if crash and crash in request["options"]:
            signal.signal(signal.SIGSEGV, signal.SIG_DFL)  # PoCL installs a handler
            os.kill(os.getpid(), signal.SIGSEGV)
        program = cl.Program(self.context, request["source"])
        try:
            program = program.build(options=list(request["options"]),
                                    cache_dir=request.get("cache_dir"))
        except cl.Error as exc:
            return {"ok": False, "error": str(exc), "kind": "build"}, None
        names = [n for n in program.get_info(cl.program_info.KERNEL_NAMES).split(";") if n]
        if not names:
            # PoCL 3.0 gives an empty kernel list for a cache entry it cannot read back.
            return {"ok": False, "error": "the built program has no kernels", "kind": "cache"}, None
        kernels = [cl.Kernel(program, n) for n in names]
        if self.is_pocl and "POCL_BINARY_SPECIALIZE_WG" in os.environ:
            # PoCL reads POCL_BINARY_SPECIALIZE_WG once per process: the parent starts
            # this process with the shapes it wants, and a new one for a program whose
            # kernels require others (render.cl's tiles). (Without it, a Worker used in
            # a process of its own, as the tests do, builds and runs only.)
            shapes = {f"{request['work_group']}-1-1"}
            for k in kernels:
                size = k.get_work_group_info(cl.kernel_work_group_info.COMPILE_WORK_GROUP_SIZE,
                                             self.device)
                if any(size):
                    shapes.add("-".join(str(int(s)) for s in size))
            have = set(os.environ.get("POCL_BINARY_SPECIALIZE_WG", "").split(","))
            missing = sorted(f"{s}-goffs0-smallgrid" for s in shapes)
            if not set(missing) <= have:
                return {"ok": False, "kind": "shapes", "shapes": missing}, None
            program.get_info(cl.program_info.BINARIES)
        return {"ok": True, "kernels": names}, program

    def probe(self, request: dict) -> dict:
        import numpy as np

        cl = self.cl
        built, program = self._build(request)
        if not built["ok"] or not request.get("run", True):
            return built
        bits, double = int(request["bits"]), bool(request["double"])
        ni, nl, items = bits // 32, bits // 64, int(request["work_group"])
        rng = np.random.default_rng(20101)
        ia = rng.integers(-1000, 1000, ni * items, dtype=np.int32)
        ib = rng.integers(-1000, 1000, ni * items, dtype=np.int32)
        la = rng.integers(-2**40, 2**40, nl * items, dtype=np.int64)
        lb = rng.integers(-2**40, 2**40, nl * items, dtype=np.int64)
        fa = rng.uniform(-50, 50, ni * items).astype(np.float32)
        fb = rng.uniform(-50, 50, ni * items).astype(np.float32)
        da = rng.uniform(-50, 50, nl * items)
        db = rng.uniform(-50, 50, nl * items)
        mf = cl.mem_flags
        queue = cl.CommandQueue(self.context)

        def up(a):
            return cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)

        outs = [np.zeros((items, 3, ni), np.int32), np.zeros((items, 2, nl), np.int64),
                np.zeros((items, 6, ni), np.float32), np.zeros((items, 5, nl), np.float64)]
        out_bufs = [cl.Buffer(self.context, mf.WRITE_ONLY, o.nbytes) for o in outs]
        program.probe_vectors(queue, (items,), (items,), *(up(a) for a in
                                                       (ia, ib, la, lb, fa, fb, da, db)),
                              *out_bufs)
        for o, b in zip(outs, out_bufs, strict=True):
            cl.enqueue_copy(queue, o, b)
        queue.finish()
        ia, ib, la, lb = (a.reshape(items, -1) for a in (ia, ib, la, lb))
        fa, fb, da, db = (a.reshape(items, -1) for a in (fa, fb, da, db))
        expected = {
            "int max": (outs[0][:, 0], np.maximum(ia, ib)),
            "int min": (outs[0][:, 1], np.minimum(ia, ib)),
            "int clamp": (outs[0][:, 2], np.clip(ia, -100, 100)),
            "long max": (outs[1][:, 0], np.maximum(la, lb)),
            "long min": (outs[1][:, 1], np.minimum(la, lb)),
            "float fmax": (outs[2][:, 0], np.fmax(fa, fb)),
            "float fmin": (outs[2][:, 1], np.fmin(fa, fb)),
            "float fabs": (outs[2][:, 2], np.abs(fa)),
            "float floor": (outs[2][:, 3], np.floor(fa)),
            "float select": (outs[2][:, 5], np.where(fa < fb, fb, fa)),
        }
        wrong = [name for name, (got, want) in expected.items() if not np.array_equal(got, want)]
        # sqrt: OpenCL allows 3 ulp in float; 1e-6 relative is within that and far
        # below what a wrong ABI gives (other lanes' values, or garbage).
        if not np.allclose(outs[2][:, 4], np.sqrt(np.abs(fb)), rtol=1e-6, atol=0):
            wrong.append("float sqrt")
        if double:
            for i, (name, want) in enumerate((("fmax", np.fmax(da, db)), ("fmin", np.fmin(da, db)),
                                              ("fabs", np.abs(da)), ("floor", np.floor(da)))):
                if not np.array_equal(outs[3][:, i], want):
                    wrong.append(f"double {name}")
            if not np.allclose(outs[3][:, 4], np.sqrt(np.abs(db)), rtol=1e-14, atol=0):
                wrong.append("double sqrt")
        return {"ok": True, "wrong": wrong}


def main() -> int:
    _die_with_parent()
    # The parent decides what a Ctrl-C does (it is sent to the whole process group).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    hello = json.loads(sys.stdin.readline() or "null")
    if hello is None:
        return 0
    worker = Worker(hello["platform"], hello["platform_version"], hello["device"],
                    int(hello.get("index", 0)))
    print(json.dumps({"ok": True, "ready": True}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        before = cache_entries()
        try:
            answer = worker.probe(request) if request["op"] == "probe" else worker.build(request)
        except Exception as exc:  # a driver error: the parent reports it, with the variant
            answer = {"ok": False, "error": f"{type(exc).__name__}: {exc}", "kind": "error"}
        answer["entries"] = touched(before)
        print(json.dumps(answer), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
