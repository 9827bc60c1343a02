"""Building the ``.cl`` programs under ``kernels/``, once per option set.

The kernels are plain OpenCL files. An installed wheel carries them as
``particles/kernels`` (found through :mod:`importlib.resources`); an editable checkout
finds the repository's top-level ``kernels/`` folder. That folder is passed as ``-I``
so that every file can ``#include "common.h"`` and the force files it needs, and the
scene's needs are expressed as ``-D`` defines.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from functools import cache
from importlib import resources
from pathlib import Path

import pyopencl as cl

from particles.errors import DeviceError, KernelBuildError
from particles.runtime.device import select_device
from particles.tuning import tuned_defines

Define = str | int | float | bool | None

#: Work-group size of the 1-D kernels (a multiple of every vendor's SIMD width).
PREFERRED_WORK_GROUP = 128


@cache
def kernel_dir() -> Path:
    """The folder holding ``common.h`` and the ``.cl`` sources."""
    packaged = resources.files("particles") / "kernels"
    if packaged.is_dir():
        return Path(str(packaged))
    checkout = Path(__file__).resolve().parents[3] / "kernels"
    if checkout.is_dir():
        return checkout
    raise KernelBuildError(
        f"the OpenCL kernels are missing: looked in {packaged} and {checkout}; "
        "reinstall the package"
    )


def format_define(name: str, value: Define) -> str:
    """``-D NAME`` for flags, ``-D NAME=value`` otherwise (floats keep full precision)."""
    if value is None or value is True:
        return f"-D{name}"
    if isinstance(value, float):
        return f"-D{name}={float(value)!r}"
    return f"-D{name}={value}"


class Runtime:
    """A context and in-order queue on one device, with a per-options program cache."""

    def __init__(self, device: str | cl.Device | None = None) -> None:
        if isinstance(device, cl.Device):
            self.device = device
        else:
            self.device = select_device(device)
        try:
            self.context = cl.Context([self.device])
            self.queue = cl.CommandQueue(self.context)
        except cl.Error as exc:
            raise DeviceError(f"cannot open OpenCL device {self.device.name!r}: {exc}") from None
        self._programs: dict[tuple[str, tuple[str, ...]], cl.Program] = {}

    @property
    def work_group_size(self) -> int:
        """The work-group size every 1-D launch uses on this device."""
        return min(PREFERRED_WORK_GROUP, self.device.max_work_group_size)

    @property
    def device_name(self) -> str:
        return f"{self.device.name.strip()} ({self.device.platform.name.strip()})"

    @property
    def has_fp64(self) -> bool:
        return bool(self.device.double_fp_config)

    def options(self, defines: Mapping[str, Define]) -> tuple[str, ...]:
        opts = [f"-I{kernel_dir()}"]
        opts += [format_define(k, v) for k, v in sorted(defines.items()) if v is not False]
        return tuple(opts)

    def tuned(self, source: str, defines: Mapping[str, Define] | None = None) -> dict[str, Define]:
        """``defines`` plus this device's layout choices for ``source``: what
        :meth:`program` builds it with."""
        return tuned_defines(self.device, source, defines or {})

    def program(self, source: str, defines: Mapping[str, Define] | None = None) -> cl.Program:
        """The built program for ``kernels/<source>`` with ``defines``; built at most once.

        The device's layout choices (:mod:`particles.tuning`) are added to ``defines``."""
        options = self.options(self.tuned(source, defines))
        key = (source, options)
        if key not in self._programs:
            path = kernel_dir() / source
            try:
                text = path.read_text()
            except OSError as exc:
                raise KernelBuildError(f"cannot read kernel source {path}: {exc}") from None
            try:
                with warnings.catch_warnings():
                    # PoCL prints an empty or chatty log on success; only failures matter.
                    warnings.simplefilter("ignore")
                    built = cl.Program(self.context, text).build(options=list(options))
            except cl.RuntimeError as exc:
                raise KernelBuildError(
                    f"building {source} with {' '.join(options)} failed on "
                    f"{self.device_name}:\n{exc}"
                ) from None
            self._programs[key] = built
        return self._programs[key]


os.environ.setdefault("PYOPENCL_COMPILER_OUTPUT", "0")
