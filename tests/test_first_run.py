"""A fresh machine's first run builds a bounded number of kernel variants.

PoCL builds a work-group function for each local size a kernel is launched with; a
launch whose local size followed the particle count compiled a new variant nearly every
frame of a growing scene (78 builds in the first 120 frames of simple-gravity). Every
launch now uses one work-group size (particles.runtime.launch): a run builds the same
variants whatever its counts. Counted in a fresh PoCL cache, in a child process, with
the kernel checks off (``PARTICLES_KERNEL_CHECK=off``): the checks compile every
variant's kernels at fixed shapes of their own in a child of the run (``bench
--first-run`` counts those), which would hide what the run's launches build.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import SYSTEMS
from particles.tools.bench import device_spec


def _run(tmp_path, runtime, frames: int, out: str) -> int:
    # The engine points PoCL at the project's cache folder whatever POCL_CACHE_DIR says
    # (particles.runtime.cachedir): both are fresh, and every .so under tmp_path counted.
    env = os.environ | {"PARTICLES_CACHE_DIR": str(tmp_path / "cache"),
                        "POCL_CACHE_DIR": str(tmp_path / "pocl"),
                        "XDG_CACHE_HOME": str(tmp_path / "xdg"),
                        "PARTICLES_KERNEL_CHECK": "off"}
    result = subprocess.run(
        [sys.executable, "-m", "particles", "run", str(SYSTEMS / "simple-gravity.psys"),
         "--frames", str(frames), "-o", str(tmp_path / out), "-q", "--device",
         device_spec(runtime.device)],
        env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return len(list(tmp_path.rglob("*.so")))


def test_a_growing_run_builds_a_bounded_number_of_variants(runtime, tmp_path):
    if not runtime.traits.is_pocl:
        pytest.skip("work-group variants are counted in PoCL's cache")
    # 40 particles are born every frame: 1 to 1,201 particles, then on to 3,601.
    first = _run(tmp_path, runtime, 30, "a")
    assert 0 < first <= 24, first
    again = _run(tmp_path, runtime, 90, "b")
    assert again == first, "a longer run, with counts never seen, built new variants"
