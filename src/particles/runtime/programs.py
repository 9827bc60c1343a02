"""Building the ``.cl`` programs under ``kernels/``, once per option set.

The kernels are plain OpenCL files. An installed wheel carries them as
``particles/kernels`` (found through :mod:`importlib.resources`); an editable checkout
finds the repository's top-level ``kernels/`` folder. That folder is passed as ``-I``
so that every file can ``#include "common.h"`` and the force files it needs, and the
scene's structure is expressed as ``-D`` defines.

One :class:`Runtime` per device holds the context, the queue, the programs built so far
and the kernels made from them: the simulation and its renderers share it, so each
kernel object is made once (making one is not free, and pyopencl warns when a program's
kernel is retrieved twice).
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
from particles.runtime import cachedir
from particles.runtime.defines import Define, define_flags, format_define
from particles.runtime.device import select_device
from particles.runtime.health import SCALAR_BITS, DeviceHealth, LayoutWarning, VariantCrash
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import tuned_defines

__all__ = ["PREFERRED_WORK_GROUP", "Define", "Runtime", "format_define", "kernel_dir",
           "round_up"]

#: Work-group size of the 1-D kernels (a multiple of every vendor's SIMD width).
PREFERRED_WORK_GROUP = 128

#: Folders searched after kernel_dir() for included files (tests add a kind's .cl here).
EXTRA_INCLUDE_DIRS: list[Path] = []


def round_up(n: int, multiple: int) -> int:
    """The smallest multiple of ``multiple`` that is >= ``n`` (and >= ``multiple``)."""
    return max(multiple, -(-n // multiple) * multiple)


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


class Runtime:
    """A context and in-order queue on one device, with a per-options program cache and
    the kernels made from those programs."""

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
        traits = DeviceTraits.of(self.device)
        self._exact_fp32 = traits.ieee_fp32_divide  # options() needs it before self.traits
        #: The compiler checks of this device, made in a child process (runtime.health).
        self.health = DeviceHealth.of(traits, _index_among_namesakes(self.device))
        #: What the engine's choices depend on about the device (read once), its widest
        #: vectors from the vector probe.
        probed = self.health.vector_bits(self.options({}), self.work_group_size)
        self.traits = traits.limited_to(_tighter(probed, _vector_bits_from_env()))
        self._programs: dict[tuple[str, tuple[str, ...]], cl.Program] = {}
        self._kernels: dict[tuple[str, tuple[str, ...], str], cl.Kernel] = {}

    @property
    def work_group_size(self) -> int:
        """The work-group size every 1-D launch uses on this device."""
        return min(PREFERRED_WORK_GROUP, self.device.max_work_group_size)

    @property
    def device_name(self) -> str:
        return f"{self.device.name.strip()} ({self.device.platform.name.strip()})"

    @property
    def is_cpu(self) -> bool:
        return self.traits.is_cpu

    @property
    def has_fp64(self) -> bool:
        return self.traits.fp64

    def options(self, defines: Mapping[str, Define]) -> tuple[str, ...]:
        includes = [f"-I{kernel_dir()}", *(f"-I{d}" for d in EXTRA_INCLUDE_DIRS)]
        # Compiler warnings (PoCL prints "36 warnings generated." on a user's first run,
        # about vector ABIs it handles) are for developers: PARTICLES_KERNEL_WARNINGS=1.
        quiet = () if os.environ.get("PARTICLES_KERNEL_WARNINGS") else ("-w",)
        # Correctly rounded float division and sqrt where a GPU offers them: the same
        # bits whatever the lane width, and the NumPy references' rounding.
        exact = ("-cl-fp32-correctly-rounded-divide-sqrt",) if self._exact_fp32 else ()
        return (*includes, *quiet, *exact, *define_flags(defines))

    def tuned(self, source: str, defines: Mapping[str, Define] | None = None) -> dict[str, Define]:
        """``defines`` plus this device's layout choices for ``source``: what
        :meth:`program` builds it with (particles.runtime.tuning)."""
        return tuned_defines(self.traits, source, defines or {})

    def program(self, source: str, defines: Mapping[str, Define] | None = None) -> cl.Program:
        """The built program for ``kernels/<source>`` with ``defines``; built at most once.

        The device's layout choices (:mod:`particles.runtime.tuning`) are added to ``defines``."""
        return self._program(source, self.options(self.tuned(source, defines)))

    def _program(self, source: str, options: tuple[str, ...]) -> cl.Program:
        key = (source, options)
        if key not in self._programs:
            path = kernel_dir() / source
            try:
                text = path.read_text()
            except OSError as exc:
                raise KernelBuildError(f"cannot read kernel source {path}: {exc}") from None
            # Never compiled here before a child process has compiled it (a crashing
            # compiler takes the child down, not the run); its result is in the caches.
            self.health.ensure(source, text, options, self.work_group_size)
            built = self._build(source, text, options)
            if not built.get_info(cl.program_info.KERNEL_NAMES):
                # A cache entry that cannot be read back (PoCL 3.0 gives no kernels):
                # removed, checked and built afresh.
                self.health.forget(source, text, options, self.work_group_size)
                self.health.ensure(source, text, options, self.work_group_size)
                built = self._build(source, text, options)
            self._programs[key] = built
        return self._programs[key]

    def _build(self, source: str, text: str, options: tuple[str, ...]) -> cl.Program:
        try:
            with warnings.catch_warnings():
                # PoCL prints an empty or chatty log on success; only failures matter.
                warnings.simplefilter("ignore")
                return cl.Program(self.context, text).build(
                    options=list(options), cache_dir=str(cachedir.pyopencl_cache()))
        except cl.RuntimeError as exc:
            raise KernelBuildError(
                f"building {source} with {' '.join(options)} failed on "
                f"{self.device_name}:\n{exc}"
            ) from None

    def prepare(self, programs) -> None:
        """Check every ``(source, defines)`` of ``programs`` (a plan's) in the child
        before any is built here; :class:`VariantCrash` for the first that crashes."""
        for program in programs:
            options = self.options(self.tuned(program.source, program.defines))
            path = kernel_dir() / program.source
            self.health.ensure(program.source, path.read_text(), options, self.work_group_size)

    def settle(self, plan_of):
        """``plan_of(traits)`` (a frame plan) for the widest vectors whose every program
        builds on this device: where one crashes the compiler, this runtime's vectors
        are narrowed (256 bits, 128, then scalars) and the plan made again, with one
        :class:`LayoutWarning` naming the device, the driver and what crashed."""
        while True:
            plan = plan_of(self.traits)
            try:
                self.prepare(plan.programs)
                return plan
            except VariantCrash as crash:
                narrower = _narrower(self.traits.vector_bits)
                if narrower is None:
                    raise KernelBuildError(
                        f"{crash} Every vector layout down to scalars crashed it; try "
                        "another OpenCL implementation: Debian's or Ubuntu's PoCL "
                        "(apt install pocl-opencl-icd), PoCL 5 or newer, or a vendor "
                        "driver, picked with --device (particles-sim devices lists them)."
                    ) from None
                words = "scalars" if narrower == SCALAR_BITS else f"{narrower}-bit vectors"
                warnings.warn(LayoutWarning(f"{crash}; falling back to {words}"),
                              stacklevel=2)
                self.traits = self.traits.limited_to(narrower)

    def kernel(self, source: str, defines: Mapping[str, Define] | None, name: str) -> cl.Kernel:
        """Kernel ``name`` of ``source`` built with ``defines`` (tuned), made once."""
        options = self.options(self.tuned(source, defines))
        key = (source, options, name)
        if key not in self._kernels:
            self._kernels[key] = cl.Kernel(self._program(source, options), name)
        return self._kernels[key]

    def built_sources(self) -> set[str]:
        """The sources built so far (tests compare them with the plan)."""
        return {source for source, _ in self._programs}


def _vector_bits_from_env() -> int | None:
    """``PARTICLES_VECTOR_BITS``: a limit on the kernels' vectors set by hand (256, 128
    or 64 for scalars), for a driver whose probe passes but whose wide code misbehaves."""
    text = os.environ.get("PARTICLES_VECTOR_BITS", "").strip()
    if not text:
        return None
    if text not in ("512", "256", "128", "64"):
        raise DeviceError(f"PARTICLES_VECTOR_BITS={text!r}: expected 512, 256, 128 or 64")
    return None if text == "512" else int(text)


def _tighter(a: int | None, b: int | None) -> int | None:
    return b if a is None else a if b is None else min(a, b)


def _narrower(bits: int | None) -> int | None:
    """The next vector limit below ``bits`` (None: none is left)."""
    order = [None, 256, 128, SCALAR_BITS]
    at = order.index(bits) if bits in order else 0
    return order[at + 1] if at + 1 < len(order) else None


def _index_among_namesakes(device: cl.Device) -> int:
    """The device's place among its platform's devices of the same name (for the
    child process, which finds it again by name)."""
    same = [d for d in device.platform.get_devices() if d.name == device.name]
    return next((i for i, d in enumerate(same) if d == device), 0)


os.environ.setdefault("PYOPENCL_COMPILER_OUTPUT", "0")
