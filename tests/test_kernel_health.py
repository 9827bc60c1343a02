"""The compiler checks (particles.runtime.health): the vector probe, every kernel variant
built first in a child process, the fallback when one crashes, signals during builds, and
a cache entry left broken.

The crashes here are made on purpose: ``PARTICLES_TEST_CRASH`` makes the child process
die with SIGSEGV on a build whose options hold the given define, as a crashing compiler
does. The real mismatch (PyPI's PoCL with a kernel library of another vector ABI) is
reproduced by scripts/mismatch_check.py, which CI runs.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO, SYSTEMS

SCENE = SYSTEMS / "orbits.psys"


def _env(cache: Path, **extra: str) -> dict[str, str]:
    env = dict(os.environ, PARTICLES_CACHE_DIR=str(cache), PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join(p for p in (str(REPO / "src"),
                                                      os.environ.get("PYTHONPATH")) if p))
    env.pop("PARTICLES_TEST_CRASH", None)
    env.pop("PARTICLES_KERNEL_CHECK", None)  # the default, whole check (conftest.py)
    env.update(extra)
    return env


def _cli(args: list[str], env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "particles", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _run(out: Path, env: dict[str, str], frames: int = 3) -> subprocess.CompletedProcess:
    return _cli(["run", str(SCENE), "--frames", str(frames), "-o", str(out), "-q"], env)


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """A cache folder that has built the scene's variants at every width (the default
    and 256 bits), and the frames they give: the tests below copy it, so that only what
    each one breaks is compiled again."""
    root = tmp_path_factory.mktemp("warm")
    cache = root / "cache"
    ref = _run(root / "ref", _env(cache))
    assert ref.returncode == 0, ref.stderr
    narrow = _run(root / "narrow", _env(cache, PARTICLES_VECTOR_BITS="256"))
    assert narrow.returncode == 0, narrow.stderr
    # The layouts give the same bits (lanes.h, render.cl), so a fallback changes nothing.
    assert (root / "narrow" / "frame_0003.png").read_bytes() == \
        (root / "ref" / "frame_0003.png").read_bytes()
    return root


def _copy_cache(warm: Path, tmp_path: Path, drop=lambda verdict: False) -> Path:
    """A copy of the warm cache without the verdicts ``drop`` picks."""
    cache = tmp_path / "cache"
    shutil.copytree(warm / "cache", cache, symlinks=True)
    verdicts_file = next(cache.glob("opencl-*/verdicts.json"))
    verdicts = json.loads(verdicts_file.read_text())
    kept = {k: v for k, v in verdicts.items() if not (isinstance(v, dict) and drop(v))}
    verdicts_file.write_text(json.dumps(kept))
    return cache


def _same_frames(a: Path, b: Path) -> bool:
    return all((a / f).read_bytes() == (b / f).read_bytes()
               for f in ("frame_0001.png", "frame_0003.png"))




def test_layouts_follow_the_vector_limit():
    """Every layout choice derives from DeviceTraits.vector_bits: 256 bits gives 8-wide
    floats and 4-wide doubles, 128 gives 4 floats and scalar doubles, 64 scalars."""
    from dataclasses import replace

    from particles.render.exact import choose_layout
    from particles.runtime.traits import GENERIC_CPU
    from particles.runtime.tuning import lane_width, pair_layout
    from particles.scene.model import Render

    expected = {None: (16, 8, 16, 8, 16), 256: (8, 4, 8, 4, 4), 128: (4, 1, 4, None, 2),
                64: (1, 1, None, None, 1)}
    for bits, (lf, ld, pf, pd, px) in expected.items():
        t = replace(GENERIC_CPU, vector_bits=bits)
        assert lane_width(t, False) == lf and lane_width(t, True) == ld, bits
        for double, width in ((False, pf), (True, pd)):
            layout = pair_layout(t, double)
            assert (layout.vector_width if layout.variant == 1 else None) == width, bits
        assert choose_layout(Render(), t)[1] == px, bits


def test_a_crashing_variant_falls_back_and_the_next_run_is_clean(warm, tmp_path):
    """A compiler crash on the integrator's widest variant (SIGSEGV in the child): the
    run falls back to 256-bit vectors, says so in one line naming the device and the
    driver, and writes the same frames as a run that never crashed; the next run
    remembers the crash (no new child dies) and is as clean."""
    from particles.runtime import Runtime

    traits = Runtime().traits
    if traits.vector_bits is not None or not traits.is_cpu:
        pytest.skip("needs a CPU device with its widest layouts")
    double = json.loads(SCENE.read_text()).get("integration", {}).get("precision") == "float64"
    lanes = f"LANES={8 if double else 16}"
    cache = _copy_cache(warm, tmp_path,
                        lambda v: v.get("what") == f"integrators/verlet.cl ({lanes})")
    for attempt in range(2):
        out = tmp_path / f"out{attempt}"
        proc = _run(out, _env(cache, PARTICLES_TEST_CRASH=f"-D{lanes}"))
        assert proc.returncode == 0, proc.stderr
        notes = [line for line in proc.stderr.splitlines() if line.strip()]
        assert len(notes) == 1, notes
        note = notes[0]
        assert note.startswith("particles-sim: note:") and "SIGSEGV" in note, note
        assert "falling back to 256-bit vectors" in note, note
        assert traits.driver in note and traits.name in note, note
        assert _same_frames(out, warm / "ref")
    verdicts = json.loads(next(cache.glob("opencl-*/verdicts.json")).read_text())
    crashes = [v for v in verdicts.values() if isinstance(v, dict) and v.get("crash")]
    assert len(crashes) == 1 and lanes in crashes[0]["what"], crashes
    assert "pending" not in verdicts


def test_no_layout_left_is_one_clear_paragraph(warm, tmp_path):
    """Every layout crashes (the define is in every program built for this device):
    exit 1, one paragraph that names the device and what to try, no traceback."""
    from particles.runtime import Runtime

    if not (Runtime().traits.is_pocl and Runtime().is_cpu):
        pytest.skip("the crash hook needs a define every program gets (PoCL's CPU device)")
    cache = _copy_cache(warm, tmp_path, lambda v: "probe" not in v.get("what", ""))
    proc = _run(tmp_path / "out", _env(cache, PARTICLES_TEST_CRASH="-DPARTICLES_SQRT_BUILTIN"))
    assert proc.returncode == 1, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "pocl-opencl-icd" in errors[0] and "--device" in errors[0], errors[0]
    assert not any((tmp_path / "out").glob("frame_*"))


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_first_builds_stops_at_once(tmp_path, signum, code):
    """SIGINT or SIGTERM while the kernels compile (an empty cache): the run ends within
    two seconds with the usual line and exit code, and writes nothing."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "particles", "run", str(SYSTEMS / "swirl.psys"),
                             "--frames", "2", "-o", str(out)], env=_env(tmp_path / "cache"),
                            stderr=subprocess.PIPE, text=True)
    _wait_for_child_compiler(proc)
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - sent < 2.0
    assert proc.returncode == code, err
    assert err.strip().splitlines() == ["particles-sim: interrupted before the first frame; "
                                        "nothing written"], err
    assert not out.exists()


def test_a_run_killed_during_its_first_builds_leaves_the_next_one_working(warm, tmp_path):
    """SIGKILL while the child compiles: the child dies with the run, and the next run,
    from the same cache, removes what was left half-written and writes the right frames."""
    cache = tmp_path / "cache"
    proc = subprocess.Popen([sys.executable, "-m", "particles", "run", str(SCENE),
                             "--frames", "3", "-o", str(tmp_path / "killed")],
                            env=_env(cache), stderr=subprocess.DEVNULL)
    children = _wait_for_child_compiler(proc)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in children), "the child outlived the run"
    again = _run(tmp_path / "next", _env(cache))
    assert again.returncode == 0, again.stderr
    assert _same_frames(tmp_path / "next", warm / "ref")


def test_a_broken_cache_entry_is_rebuilt(warm, tmp_path):
    """PoCL's saved bitcode of a variant cut short (a crash or a full disk while it was
    written): the next run notices, builds it afresh and exits cleanly (PoCL 3.0 itself
    reads such an entry and aborts at exit)."""
    cache = _copy_cache(warm, tmp_path)
    verdicts = json.loads(next(cache.glob("opencl-*/verdicts.json")).read_text())
    bitcode = [name for v in verdicts.values() if isinstance(v, dict) and v.get("ok")
               and v.get("what", "").startswith("integrators/")
               for name in v.get("files", {}) if name.endswith("program.bc")]
    if not bitcode:
        pytest.skip("the default device keeps no PoCL cache entries")
    for name in bitcode:
        with open(next(cache.glob("opencl-*/pocl")) / name, "r+b") as f:
            f.truncate(100)
    again = _run(tmp_path / "b", _env(cache))
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr and "LLVM" not in again.stderr
    assert _same_frames(tmp_path / "b", warm / "ref")


def test_verdicts_are_remembered(warm, tmp_path):
    """A process with a cache that has seen the scene asks no child: the probe's and
    every variant's verdicts are read back."""
    cache = _copy_cache(warm, tmp_path)
    code = ("import particles.runtime.health as h\n"
            "started = []\n"
            "real = h._Child.__init__\n"
            "def counting(self, hello): started.append(1); real(self, hello)\n"
            "h._Child.__init__ = counting\n"
            "from particles import Simulation\n"
            f"Simulation({str(SCENE)!r}).step(1)\n"
            "print(len(started))\n")
    run = subprocess.run([sys.executable, "-c", code], env=_env(cache), capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert int(run.stdout.split()[-1]) == 0


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def _wait_for_child_compiler(proc: subprocess.Popen, timeout: float = 60) -> list[int]:
    """Wait until ``proc`` has a kernel-build child process, then a moment more; its
    pids."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the run ended before it built anything"
        children = _children(proc.pid)
        if children:
            time.sleep(0.3)
            return children
        time.sleep(0.05)
    raise AssertionError("no kernel-build child process appeared")


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            cmdline = (stat.parent / "cmdline").read_bytes()
            if b"particles.runtime.worker" in cmdline:
                found.append(int(stat.parent.name))
    return found


def test_probe_is_right_at_every_width_allowed(runtime):
    """The probe, run here (not in the child), at every width the device was given:
    each built-in it calls matches NumPy. A device whose wide vectors are wrong gets
    narrower ones; none is left with wrong ones."""
    from particles.runtime.worker import Worker

    t = runtime.traits
    text = (REPO / "kernels" / "probe.cl").read_text()
    worker = Worker(t.platform, t.platform_version, t.name, runtime.health.hello["index"])
    allowed = [b for b in (512, 256, 128) if t.vector_bits is None or b <= t.vector_bits]
    if not allowed:
        pytest.skip(f"{t.label} runs scalars only")
    for bits in allowed:
        options = [*runtime.options({}), f"-DPROBE_BITS={bits}", *(["-DPROBE_DOUBLE"] * t.fp64)]
        answer = worker.probe({"source": text, "options": options, "bits": bits,
                               "double": t.fp64, "run": True,
                               "work_group": runtime.work_group_size})
        assert answer["ok"] and answer["wrong"] == [], (bits, answer)
