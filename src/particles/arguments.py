"""The checks of what :class:`particles.core.SimulationCore` is given: the scene, the
device or runtime, the seed. Misuse is a TypeError or ValueError saying what was
expected (a device that does not exist is a DeviceError, as for any name)."""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from particles.errors import DeviceError
from particles.runtime import Runtime
from particles.scene import from_dict, load
from particles.scene.model import System


def checked_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be a whole number, not {seed!r}")
    if not 0 <= int(seed) < 2**63:
        raise ValueError(f"seed must be from 0 to 2**63 - 1, not {seed}")
    return int(seed)


def scene_of(system: object) -> System:
    """The scene ``Simulation`` was given: a System, a ``.psys`` path or a dict."""
    if isinstance(system, System):
        return system
    if isinstance(system, str) and system.lstrip().startswith("{"):
        raise TypeError("Simulation takes a scene, a .psys path or a dict, not JSON text; "
                        "build the scene with particles.loads(text) first")
    if isinstance(system, (str, os.PathLike)):
        return load(system)
    if isinstance(system, Mapping):
        return from_dict(dict(system))
    raise TypeError(f"Simulation takes a scene: a particles.scene.System (from "
                    f"particles.load), a .psys path or a dict of the file's keys; got "
                    f"{type(system).__name__}")


def check_device(device: object, runtime: object) -> None:
    if runtime is not None:
        if not isinstance(runtime, Runtime):
            raise TypeError(f"runtime must be a particles.runtime.Runtime, not "
                            f"{type(runtime).__name__}")
        if device is not None:
            raise ValueError("give Simulation a device or a runtime, not both (a runtime "
                             "already has its device)")
        return
    if device is None or isinstance(device, cl.Device):
        return
    if not isinstance(device, str):
        raise TypeError(f"device must be a name substring or a 'platform:device' index such "
                        f"as '0:0' (a str), a pyopencl.Device or None; got {device!r}")
    if not device.strip():  # a DeviceError, as for any name that matches no device
        raise DeviceError("device: got an empty name; expected a name substring or a "
                          "'platform:device' index such as '0:0' (None: the default device)")
