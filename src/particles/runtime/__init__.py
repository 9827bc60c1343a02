"""The OpenCL layer: choosing a device and building the ``.cl`` programs."""

# Before anything can open an OpenCL platform: PoCL reads its cache folder once.
from particles.runtime import cachedir

cachedir.install()

from particles.runtime.device import describe_devices, select_device  # noqa: E402
from particles.runtime.programs import Runtime, kernel_dir  # noqa: E402

__all__ = ["Runtime", "describe_devices", "kernel_dir", "select_device"]
