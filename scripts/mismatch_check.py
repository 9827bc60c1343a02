"""PyPI's PoCL with a kernel library of the wrong vector ABI, made on purpose: the
engine must see it and build every kernel variant of the shipped scenes all the same.

    python scripts/mismatch_check.py [SCENE ...] [--keep DIR]

PyPI's PoCL 3.0 (LLVM 14) builds kernels for the CPU LLVM names (``znver3`` on an AMD
Zen 4) but links the built-in library it picks from the host's features (the AVX-512
one there). 512-bit vector arguments are then passed in registers on one side of a call
and in memory on the other: wrong results, compiler crashes and hangs (docs/robustness.md).
Any x86 machine can be given the same mismatch: a private copy of PoCL's tree (its
library, copied, and its files, linked) whose kernel-library slots all hold the AVX-512
library (on a host with AVX-512: all hold the AVX2 one), found through an ICD file of
its own (``OCL_ICD_VENDORS``). The AVX-512 code could not run on a CPU without it, so
the check compiles without running (``PARTICLES_KERNEL_CHECK=compile``): in a fresh
cache folder it requires that

1. the vector probe finds the mismatch (the device's vectors are limited), and
2. every program of every shipped scene's plan, with its own integrator and again with
   rk4 in float64, is built and compiled to machine code for its launch shapes, in the
   engine's child process, without a crash; and
3. the control: the first scene's programs with unlimited vectors do crash the compiler
   there (else the tree did not reproduce the bug).

Exit 0 when both hold, 1 otherwise; one line per scene.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: The check, in a child whose environment sees only the private PoCL.
CHILD = r"""
import json, sys, time, warnings
from particles.engine.build import plan_frame
from particles.runtime import Runtime
from particles.scene.loader import from_dict

with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    runtime = Runtime()
print(json.dumps({"vector_bits": runtime.traits.vector_bits,
                  "device": runtime.health.describe(),
                  "notes": [str(w.message) for w in caught]}), flush=True)
for path in sys.argv[1:]:
    doc = json.loads(open(path).read())
    for label in ("its own", "rk4 float64"):
        if label != "its own":
            doc.setdefault("integration", {}).update(kernel="rk4", precision="float64")
        start = time.monotonic()
        try:
            plan = plan_frame(from_dict(doc, source=path), runtime.traits)
            runtime.prepare(plan.programs)
            result = {"ok": True, "programs": len(plan.programs)}
        except Exception as exc:
            result = {"ok": False, "error": " ".join(str(exc).split())[:600]}
        result.update(scene=path, integrator=label, seconds=time.monotonic() - start)
        print(json.dumps(result), flush=True)
# The control: the same programs with the vectors unlimited must crash the compiler here,
# or the tree did not reproduce the bug and the lines above prove nothing.
from particles.runtime.health import VariantCrash
doc = json.loads(open(sys.argv[1]).read())
plan = plan_frame(from_dict(doc, source=sys.argv[1]), runtime.traits.limited_to(None))
try:
    runtime.prepare(plan.programs)
    control = {"crashed": False}
except VariantCrash as exc:
    control = {"crashed": True, "error": " ".join(str(exc).split())[:300]}
print(json.dumps({"control": control, "scene": sys.argv[1]}), flush=True)
"""


def pypi_pocl() -> tuple[Path, Path]:
    """PyPI's libpocl and its data folder (kernel libraries, headers)."""
    import pocl_binary_distribution
    import pyopencl

    libs = Path(pyopencl.__file__).parent / ".libs"
    library = next(iter(sorted(libs.glob("libpocl*.so*"))), None)
    data = Path(pocl_binary_distribution.__file__).parent / ".libs" / "share" / "pocl"
    if library is None or not data.is_dir():
        raise SystemExit(f"PyPI's PoCL not found (looked in {libs} and {data})")
    return library, data


def host_has(flag: str) -> bool:
    try:
        return any(flag in line.split() for line in open("/proc/cpuinfo")
                   if line.startswith("flags"))
    except OSError:
        return False


def make_tree(root: Path) -> Path:
    """The private PoCL tree under ``root``; returns its vendors folder."""
    library, data = pypi_pocl()
    # libpocl finds its files at $ORIGIN/../../pocl_binary_distribution/.libs (RELOC).
    libdir = root / "pyopencl" / ".libs"
    share = root / "pocl_binary_distribution" / ".libs" / "share" / "pocl"
    libdir.mkdir(parents=True)
    share.mkdir(parents=True)
    shutil.copy2(library, libdir / library.name)
    for dep in data.parent.parent.glob("*.so*"):  # libhwloc beside the data
        shutil.copy2(dep, root / "pocl_binary_distribution" / ".libs" / dep.name)
    wrong = "avx2" if host_has("avx512f") else "avx512"
    wrong_library = data / f"kernel-x86_64-unknown-linux-gnu-{wrong}.bc"
    if not wrong_library.exists():
        raise SystemExit(f"{wrong_library} not found: PoCL's kernel libraries changed")
    for item in data.iterdir():
        target = wrong_library if item.name.startswith("kernel-") else item
        (share / item.name).symlink_to(target)
    vendors = root / "vendors"
    vendors.mkdir()
    (vendors / "pocl-mismatch.icd").write_text(str(libdir / library.name) + "\n")
    print(f"private PoCL tree in {root}: every kernel-library slot holds {wrong_library.name}")
    return vendors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", type=Path)
    ap.add_argument("--keep", type=Path, help="build the tree here and keep it")
    args = ap.parse_args(argv)
    scenes = [str(p) for p in (args.scenes or sorted((REPO / "systems").glob("*.psys")))]
    root = args.keep or Path(tempfile.mkdtemp(prefix="particles-mismatch-"))
    try:
        if args.keep and root.exists():
            shutil.rmtree(root)
        vendors = make_tree(root)
        env = dict(os.environ, OCL_ICD_VENDORS=str(vendors),
                   PARTICLES_CACHE_DIR=str(root / "cache"), PARTICLES_KERNEL_CHECK="compile",
                   PYTHONPATH=os.pathsep.join(p for p in (str(REPO / "src"),
                                                          os.environ.get("PYTHONPATH")) if p))
        env.pop("PYOPENCL_CTX", None)
        proc = subprocess.Popen([sys.executable, "-c", CHILD, *scenes], env=env,
                                stdout=subprocess.PIPE, text=True)
        failed = 0
        first = json.loads(proc.stdout.readline() or "{}")
        bits = first.get("vector_bits")
        print(f"device: {first.get('device')}")
        for note in first.get("notes", []):
            print(f"  note: {note}")
        if bits is None:
            print("FAIL the vector probe did not find the mismatch (vectors not limited)")
            failed += 1
        else:
            print(f"ok   the vector probe limits vectors to {bits} bits")
        for line in proc.stdout:
            r = json.loads(line)
            if "control" in r:
                crashed = r["control"]["crashed"]
                failed += not crashed
                print(f"{'ok  ' if crashed else 'FAIL'} control: {Path(r['scene']).name} with "
                      f"unlimited vectors {'crashes the compiler' if crashed else 'built'}"
                      + (f" ({r['control']['error'][:160]})" if crashed else ""), flush=True)
                continue
            name = f"{Path(r['scene']).name} ({r['integrator']})"
            if r["ok"]:
                print(f"ok   {name}: {r['programs']} programs compiled, {r['seconds']:.1f} s",
                      flush=True)
            else:
                failed += 1
                print(f"FAIL {name}: {r['error']}", flush=True)
        if proc.wait() != 0:
            failed += 1
            print(f"FAIL the check's process ended with exit code {proc.returncode}")
        print(f"{failed} failure(s)")
        return 1 if failed else 0
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
