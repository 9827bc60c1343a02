"""Shared fixtures: one OpenCL runtime per device, skipped cleanly where none exists."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The suite builds about a thousand kernel variants. Each one compiled first in a child
# process (particles.runtime.health, the default for users) would nearly double a cold
# suite's time, so the tests keep the vector probe (no device gets layouts it computes
# wrongly) and build in-process; tests/test_kernel_health.py runs the whole check, crash,
# fallback and signals included, in processes of its own with the default.
os.environ.setdefault("PARTICLES_KERNEL_CHECK", "probe")

REPO = Path(__file__).resolve().parents[1]
SYSTEMS = REPO / "systems"
SHARED_SYSTEMS = REPO.parent / "shared" / "original-systems"


def _device_specs() -> list[str]:
    """Devices to test on: PARTICLES_TEST_DEVICES (comma-separated specs) or the default."""
    spec = os.environ.get("PARTICLES_TEST_DEVICES", "")
    return [s.strip() for s in spec.split(",") if s.strip()] or ["default"]


_runtimes: dict[str, object] = {}


@pytest.fixture(scope="session", params=_device_specs())
def runtime(request):
    """A :class:`particles.runtime.Runtime` on each test device; skips when absent."""
    from particles.errors import DeviceError
    from particles.runtime import Runtime

    spec = request.param
    if spec not in _runtimes:
        try:
            _runtimes[spec] = Runtime(None if spec == "default" else spec)
        except (DeviceError, ImportError) as exc:
            _runtimes[spec] = exc
    rt = _runtimes[spec]
    if isinstance(rt, Exception):
        pytest.skip(f"OpenCL device {spec!r} not available: {rt}")
    return rt


@pytest.fixture
def seed() -> int:
    """A fresh random seed per test, reported on failure so that it can be reproduced.

    PARTICLES_TEST_SEED (an integer) replays one: every test that takes this fixture
    then draws that seed instead of a fresh one.
    """
    import secrets

    fixed = os.environ.get("PARTICLES_TEST_SEED", "").strip()
    return int(fixed) if fixed else secrets.randbits(32)


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail a test that builds a simulation (the check must come before)."""
    from particles.simulation import Simulation

    def refuse(self, *args, **kwargs):
        raise AssertionError("a simulation was built")

    monkeypatch.setattr(Simulation, "__init__", refuse)
