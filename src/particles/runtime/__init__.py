"""The OpenCL layer: choosing a device and building the ``.cl`` programs."""

from particles.runtime.device import describe_devices, select_device
from particles.runtime.programs import Runtime, kernel_dir

__all__ = ["Runtime", "describe_devices", "kernel_dir", "select_device"]
