"""Launching kernels and moving bytes, counted, with one work-group size.

Every 1-D kernel is launched with the runtime's fixed work-group size over a global size
rounded up to a multiple of it (the kernels guard ``gid >= count``). Letting the driver
choose the local size makes PoCL build a new work-group function for each new count:
a run whose particle count grows would compile a variant nearly every frame. With one
size a run builds a bounded number of variants whatever its counts
(tests/test_first_run.py counts them).

A :class:`Launcher` belongs to one simulation (its renderers use it too): it counts the
launches of each kernel and the bytes crossing to and from the device, which is how the
tests check that a run does exactly what its plan says.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pyopencl as cl

from particles.errors import DeviceError
from particles.runtime.programs import Runtime, round_up

#: What OpenCL answers when a buffer cannot be given memory. Drivers that allocate at a
#: buffer's first use (NVIDIA's) answer at that use, often OUT_OF_RESOURCES.
MEMORY_CODES = frozenset({cl.status_code.OUT_OF_RESOURCES,
                          cl.status_code.MEM_OBJECT_ALLOCATION_FAILURE,
                          cl.status_code.OUT_OF_HOST_MEMORY})


@contextmanager
def device_memory(device: cl.Device, nbytes: int, what: str) -> Iterator[None]:
    """Turn the driver's out-of-memory answers inside into a :class:`DeviceError` that
    says what did not fit (the memory check before allocating counts what the scene
    needs; what other programs hold on the device, it cannot see)."""
    try:
        yield
    except cl.Error as exc:
        if getattr(exc, "code", None) not in MEMORY_CODES:
            raise
        raise DeviceError(
            f"{device.name.strip()} could not give memory to {what} ({nbytes / 2**30:.2f} "
            f"GiB; {exc.routine} answered {cl.status_code.to_string(exc.code)}); expected a "
            f"scene with fewer particles, or a device with more free memory (programs "
            f"already using the device count too).") from None


class Launcher:
    """Counted launches, uploads and downloads on one runtime's queue."""

    def __init__(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self.queue = runtime.queue
        self.work_group = runtime.work_group_size
        #: Launches of each kernel so far, by name.
        self.counts: Counter[str] = Counter()
        self.bytes_up = 0
        self.bytes_down = 0
        #: Copies of each state buffer back to the host (Simulation.download), by name.
        self.downloads: Counter[str] = Counter()

    def launch(self, name: str, kernel: cl.Kernel, items: int, *args) -> None:
        """``items`` work items of ``kernel`` (none at all for 0: OpenCL has no empty
        ranges), in work-groups of the fixed size."""
        if items <= 0:
            return
        wg = self.work_group
        kernel(self.queue, (round_up(items, wg),), (wg,), *args)
        self.counts[name] += 1

    def launch_shaped(self, name: str, kernel: cl.Kernel, global_size: tuple[int, ...],
                      local_size: tuple[int, ...], *args) -> None:
        """A launch whose shape the kernel itself fixes (a tile per work-group, one work
        item per grid copy); its local size never follows a count either."""
        kernel(self.queue, global_size, local_size, *args)
        self.counts[name] += 1

    def upload(self, buffer: cl.Buffer, host: np.ndarray, *, offset: int = 0,
               blocking: bool = False) -> int:
        """Copy ``host`` into ``buffer`` from byte ``offset``; returns the bytes sent."""
        data = np.ascontiguousarray(host)
        cl.enqueue_copy(self.queue, buffer, data, dst_offset=offset, is_blocking=blocking)
        self.bytes_up += data.nbytes
        return data.nbytes

    def download(self, host: np.ndarray, buffer: cl.Buffer, *, blocking: bool = True) -> None:
        """Copy the start of ``buffer`` into ``host``."""
        cl.enqueue_copy(self.queue, host, buffer, is_blocking=blocking)
        self.bytes_down += host.nbytes

    def fill(self, buffer: cl.Buffer, pattern: np.generic, nbytes: int) -> None:
        """Set ``nbytes`` of ``buffer`` to ``pattern`` on the device (nothing crosses)."""
        if nbytes > 0:
            cl.enqueue_fill_buffer(self.queue, buffer, pattern, 0, nbytes)


class GrowingBuffer:
    """A device buffer of ``item_bytes`` per item that grows geometrically (never per
    frame) to hold at least the items asked for, rounded up to ``granule`` items."""

    def __init__(self, context: cl.Context, item_bytes: int, granule: int = 1,
                 flags: int = cl.mem_flags.READ_WRITE) -> None:
        self.context = context
        self.item_bytes = item_bytes
        self.granule = granule
        self.flags = flags
        self.items = 0
        self.buffer: cl.Buffer | None = None

    def get(self, items: int) -> cl.Buffer:
        """The buffer, grown first if it holds fewer than ``items``."""
        wanted = round_up(items, self.granule)
        if self.buffer is None or wanted > self.items:
            self.items = max(wanted, 2 * self.items)
            self.buffer = cl.Buffer(self.context, self.flags, self.items * self.item_bytes)
        return self.buffer
