"""What the engine's choices depend on about a device, read once.

The frame plan (what is compiled, launched and copied) and the per-device layout
choices (:mod:`particles.runtime.tuning`, the render tile, the splat's grid copies) are
functions of these traits, so that ``particles-sim plan --device D`` says exactly what a
run on D does. :data:`GENERIC_CPU` stands in where no OpenCL device can be opened.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class DeviceTraits:
    name: str
    platform: str
    is_cpu: bool
    is_pocl: bool
    is_nvidia: bool
    fp64: bool
    int64_atomics: bool
    compute_units: int
    max_alloc_bytes: int
    max_work_group: int
    #: The driver's version string and the platform's (which names PoCL's LLVM).
    driver: str = ""
    platform_version: str = ""
    #: The device's own version string (PoCL's names the compiler's target CPU).
    device_version: str = ""
    #: The widest vector, in bits, that kernels may use on this device; None: no limit.
    #: Set from the device's vector probe (particles.runtime.health), never guessed.
    vector_bits: int | None = None
    #: A GPU that can divide and take square roots of floats correctly rounded when
    #: asked (CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT): kernels are built so, since the
    #: default there is an approximation that a vector of lanes and a single lane may
    #: round differently (CPU compilers already round correctly).
    ieee_fp32_divide: bool = False

    @classmethod
    def of(cls, device) -> DeviceTraits:
        """The traits of a ``pyopencl.Device`` (or traits, returned as they are)."""
        if isinstance(device, DeviceTraits):
            return device
        import pyopencl as cl

        platform = device.platform.name.strip()
        return cls(
            name=device.name.strip(),
            platform=platform,
            is_cpu=bool(device.type & cl.device_type.CPU),
            is_pocl="portable computing language" in platform.lower(),
            is_nvidia="nvidia" in (platform + " " + device.vendor).lower(),
            fp64=bool(device.double_fp_config),
            int64_atomics="cl_khr_int64_base_atomics" in device.extensions,
            compute_units=int(device.max_compute_units),
            max_alloc_bytes=int(device.max_mem_alloc_size),
            max_work_group=int(device.max_work_group_size),
            driver=str(device.driver_version).strip(),
            platform_version=str(device.platform.version).strip(),
            device_version=str(device.version).strip(),
            ieee_fp32_divide=not device.type & cl.device_type.CPU and bool(
                device.single_fp_config & cl.device_fp_config.CORRECTLY_ROUNDED_DIVIDE_SQRT),
        )

    def limited_to(self, bits: int | None) -> DeviceTraits:
        """These traits with kernels' vectors limited to ``bits`` (None: no limit)."""
        return replace(self, vector_bits=bits)

    def fits(self, lanes: int, element_bytes: int) -> bool:
        """Whether a vector of ``lanes`` elements of ``element_bytes`` is allowed here."""
        return self.vector_bits is None or lanes * element_bytes * 8 <= self.vector_bits

    @property
    def compiler(self) -> str:
        """The kernel compiler, where the driver says: PoCL's LLVM version and target
        CPU (``LLVM 14.0.6, target znver3``); empty for other drivers."""
        llvm = re.search(r"LLVM (\d[\w.]*)", self.platform_version)
        cpu = re.search(r"HSTR: \S+-([\w.]+)$", self.device_version)
        parts = [f"LLVM {llvm.group(1)}" if llvm else "", f"target {cpu.group(1)}" if cpu else ""]
        return ", ".join(p for p in parts if p)

    @property
    def label(self) -> str:
        return f"{self.name} ({self.platform})"


#: A two-core PoCL CPU device, for plans made where no OpenCL device can be opened.
GENERIC_CPU = DeviceTraits(name="generic CPU", platform="Portable Computing Language",
                           is_cpu=True, is_pocl=True, is_nvidia=False, fp64=True,
                           int64_atomics=True, compute_units=2, max_alloc_bytes=2**32,
                           max_work_group=4096)
