"""Device choice: explicit spec, then PYOPENCL_CTX, then PoCL's CPU device, never Oclgrind."""

from __future__ import annotations

import pyopencl as cl
import pytest

from particles.errors import DeviceError
from particles.runtime import device as devmod
from particles.runtime import launch


class FakePlatform:
    def __init__(self, name, version="OpenCL 3.0"):
        self.name = name
        self.version = version


class FakeDevice:
    def __init__(self, name, kind=cl.device_type.CPU):
        self.name = name
        self.type = kind


ENTRIES = [
    (0, 0, FakePlatform("Oclgrind"), FakeDevice("Oclgrind Simulator")),
    (1, 0, FakePlatform("NVIDIA CUDA"), FakeDevice("NVIDIA H100", cl.device_type.GPU)),
    (2, 0, FakePlatform("Portable Computing Language"), FakeDevice("pthread-Xeon")),
]


@pytest.fixture
def fake(monkeypatch):
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    entries = list(ENTRIES)
    monkeypatch.setattr(devmod, "all_devices", lambda: entries)
    return entries


def test_default_is_pocl_cpu(fake):
    assert devmod.select_device().name == "pthread-Xeon"


def test_default_is_the_pocl_shipped_with_the_package(fake, monkeypatch):
    """A distribution's PoCL listed first does not become the default: the one
    installed with the package (pocl-binary-distribution's version) stays it."""
    monkeypatch.setattr(devmod, "_shipped_pocl_version", lambda: "3.0")
    fake.insert(0, (3, 0, FakePlatform("Portable Computing Language",
                                       "OpenCL 3.0 PoCL 3.1+debian  Linux"),
                    FakeDevice("pthread-haswell")))
    fake[3] = (2, 0, FakePlatform("Portable Computing Language",
                                  "OpenCL 3.0 PoCL 3.0-rc2  Linux"), FakeDevice("pthread-Xeon"))
    assert devmod.select_device().name == "pthread-Xeon"
    monkeypatch.setattr(devmod, "_shipped_pocl_version", lambda: None)
    assert devmod.select_device().name == "pthread-haswell"  # no shipped PoCL: the first


def test_default_skips_oclgrind_without_pocl(fake):
    del fake[2]
    assert devmod.select_device().name == "NVIDIA H100"


def test_oclgrind_alone_is_never_chosen_silently(fake):
    del fake[1:]
    with pytest.raises(DeviceError, match="oclgrind"):
        devmod.select_device()
    assert devmod.select_device("oclgrind").name == "Oclgrind Simulator"


def test_pyopencl_ctx_is_honoured(fake, monkeypatch):
    monkeypatch.setenv("PYOPENCL_CTX", "1:0")
    assert devmod.select_device().name == "NVIDIA H100"
    monkeypatch.setenv("PYOPENCL_CTX", "0")
    assert devmod.select_device().name == "Oclgrind Simulator"  # asked for explicitly


def test_explicit_spec_beats_environment(fake, monkeypatch):
    monkeypatch.setenv("PYOPENCL_CTX", "1:0")
    assert devmod.select_device("pthread").name == "pthread-Xeon"
    assert devmod.select_device("2:0").name == "pthread-Xeon"


def test_unknown_spec_lists_devices(fake):
    with pytest.raises(DeviceError) as info:
        devmod.select_device("radeon")
    assert "radeon" in str(info.value) and "1:0 NVIDIA H100" in str(info.value)


def _driver_error(code: int) -> cl.Error:
    record = cl._cl._ErrorRecord(msg="", code=code, routine="clEnqueueWriteBuffer")
    return cl.RuntimeError(record)


@pytest.mark.parametrize("code", sorted(launch.MEMORY_CODES))
def test_a_driver_out_of_memory_is_one_clear_device_error(runtime, code):
    """Drivers that allocate at first use (NVIDIA's) answer OUT_OF_RESOURCES at that use:
    the run stops with what did not fit, never a pyopencl traceback."""
    with pytest.raises(DeviceError, match=r"could not give memory to 1,000 particle slots "
                                          r"\(0\.50 GiB; clEnqueueWriteBuffer answered"):
        with launch.device_memory(runtime.device, 2**29, "1,000 particle slots"):
            raise _driver_error(code)


def test_other_driver_errors_pass_through(runtime):
    with pytest.raises(cl.RuntimeError):
        with launch.device_memory(runtime.device, 1, "one slot"):
            raise _driver_error(cl.status_code.INVALID_VALUE)
