"""Choosing an OpenCL device.

Order of preference: an explicit ``device=`` / ``--device``, then ``PYOPENCL_CTX``,
then the PoCL CPU device installed from PyPI with the package (before any other PoCL,
such as a distribution's), then another PoCL CPU device, then the first device found.
The Oclgrind simulator is a debugging device about a thousand times slower than real
hardware, so it is only ever chosen when asked for by name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import pyopencl as cl

from particles.errors import DeviceError


@dataclass(frozen=True)
class DeviceInfo:
    platform_index: int
    device_index: int
    platform: str
    name: str
    kind: str
    compute_units: int
    global_mem_bytes: int
    max_alloc_bytes: int
    fp64: bool

    @property
    def index(self) -> str:
        return f"{self.platform_index}:{self.device_index}"


def _platforms() -> list[cl.Platform]:
    try:
        return cl.get_platforms()
    except cl.Error as exc:  # no ICD loader or no platform at all
        raise DeviceError(
            f"no OpenCL platform found ({exc}); install the package with its dependencies "
            "(pocl-binary-distribution provides a CPU device) or a vendor OpenCL driver"
        ) from None


def _is_oclgrind(platform: cl.Platform, device: cl.Device) -> bool:
    return "oclgrind" in (platform.name + " " + device.name).lower()


def _is_pocl_cpu(platform: cl.Platform, device: cl.Device) -> bool:
    return "portable computing language" in platform.name.lower() and bool(
        device.type & cl.device_type.CPU
    )


def _shipped_pocl_version() -> str | None:
    """The version of the PoCL installed with the package (pocl-binary-distribution)."""
    try:
        from importlib.metadata import version

        return version("pocl-binary-distribution")
    except Exception:  # not installed (a system OpenCL only)
        return None


def all_devices() -> list[tuple[int, int, cl.Platform, cl.Device]]:
    found = []
    for pi, platform in enumerate(_platforms()):
        try:
            devices = platform.get_devices()
        except cl.Error:
            continue
        for di, device in enumerate(devices):
            found.append((pi, di, platform, device))
    return found


def info(pi: int, di: int, platform: cl.Platform, device: cl.Device) -> DeviceInfo:
    return DeviceInfo(
        platform_index=pi,
        device_index=di,
        platform=platform.name.strip(),
        name=device.name.strip(),
        kind=cl.device_type.to_string(device.type),
        compute_units=device.max_compute_units,
        global_mem_bytes=device.global_mem_size,
        max_alloc_bytes=device.max_mem_alloc_size,
        fp64=bool(device.double_fp_config),
    )


def describe_devices() -> list[DeviceInfo]:
    """Every OpenCL device present, in ``platform:device`` index order."""
    return [info(*entry) for entry in all_devices()]


def _match(spec: str, entries: list) -> tuple[int, int, cl.Platform, cl.Device]:
    spec = spec.strip()
    if ":" in spec and all(part.strip().isdigit() for part in spec.split(":", 1)):
        pi, di = (int(part) for part in spec.split(":", 1))
        for entry in entries:
            if entry[0] == pi and entry[1] == di:
                return entry
    elif spec.isdigit():
        # PYOPENCL_CTX allows a bare platform index: its first device.
        for entry in entries:
            if entry[0] == int(spec):
                return entry
    else:
        needle = spec.lower()
        for entry in entries:
            if needle in f"{entry[2].name} {entry[3].name}".lower():
                return entry
    listing = "; ".join(
        f"{pi}:{di} {d.name.strip()} ({p.name.strip()})" for pi, di, p, d in entries
    )
    raise DeviceError(
        f"no OpenCL device matches {spec!r}; expected a name substring or a "
        f"'platform:device' index among: {listing or 'no devices'}"
    )


def select_device(spec: str | None = None) -> cl.Device:
    """The device for ``spec`` (name substring or ``platform:device``), else the default."""
    entries = all_devices()
    if not entries:
        raise DeviceError("no OpenCL device found on any platform")
    if spec:
        return _match(spec, entries)[3]
    env = os.environ.get("PYOPENCL_CTX", "").strip()
    if env:
        return _match(env, entries)[3]
    pocl = [(platform, device) for _, _, platform, device in entries
            if _is_pocl_cpu(platform, device)]
    shipped = _shipped_pocl_version()
    for platform, device in pocl:
        # The PoCL that came with the package before any other (a system PoCL beside it
        # is picked with --device): the default does not change when one is installed.
        if shipped and f"PoCL {shipped}" in platform.version:
            return device
    if pocl:
        return pocl[0][1]
    for _, _, platform, device in entries:
        if not _is_oclgrind(platform, device):
            return device
    raise DeviceError(
        "the only OpenCL device is the Oclgrind simulator, which is used only when asked "
        "for by name (--device oclgrind)"
    )
