"""The neighbour grid on the host side: its buffers and its launches (kernels/grid.cl).

Boids with a perception radius find their neighbours through a uniform grid of spatial
hashing: a table of buckets, a power of two at least as large as the slots (a load of
at most one particle per bucket on average), rebuilt at every evaluation of the pairwise
forces. The table grows with the particle buffers, never per frame.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from particles.runtime.launch import GrowingBuffer, Launcher

#: The smallest table of buckets.
MIN_BUCKETS = 1024


def buckets_for(capacity: int) -> int:
    """The table's size for ``capacity`` slots: a power of two >= capacity."""
    return max(MIN_BUCKETS, 1 << max(0, capacity - 1).bit_length())


class NeighbourGrid:
    """The grid's buffers for one run, and the five launches of one evaluation."""

    def __init__(self, context: cl.Context, real_bytes: int, work_group_size: int) -> None:
        self.work_group_size = work_group_size
        self.particle_bucket = GrowingBuffer(context, 4)
        self.sorted = GrowingBuffer(context, 4)
        self.bucket_count = GrowingBuffer(context, 4)
        self.bucket_offset = GrowingBuffer(context, 4)
        self.bucket_cursor = GrowingBuffer(context, 4)
        self.sorted_pos = GrowingBuffer(context, 4 * real_bytes)
        self.sorted_motion = GrowingBuffer(context, 4 * real_bytes)

    def run(self, kernel: str, k: cl.Kernel, launcher: Launcher, *, pos: cl.Buffer,
            motion: cl.Buffer, death: cl.Buffer | None, pair_accel: cl.Buffer,
            params: cl.Buffer, count: int, capacity: int, step: bytes) -> None:
        """One of grid.cl's launches (``kernel``, built as ``k``) of an evaluation at the
        positions ``pos`` (with their ``motion``) of ``count`` slots in use."""
        buckets = buckets_for(capacity)
        mask = np.uint32(buckets - 1)
        n = np.uint32(count)
        if kernel == "grid_count":
            table = self.bucket_count.get(buckets)
            launcher.fill(table, np.uint32(0), buckets * 4)
            launcher.launch(kernel, k, count, pos, death, params, n, step, mask, table,
                            self.particle_bucket.get(capacity), pair_accel)
        elif kernel == "grid_scan":
            wg = self.work_group_size
            launcher.launch_shaped(kernel, k, (wg,), (wg,), self.bucket_count.get(buckets),
                                   np.uint32(buckets), self.bucket_offset.get(buckets),
                                   cl.LocalMemory(4 * wg))
        elif kernel == "grid_scatter":
            cursor = self.bucket_cursor.get(buckets)
            launcher.fill(cursor, np.uint32(0), buckets * 4)
            launcher.launch(kernel, k, count, self.particle_bucket.get(capacity), n,
                            self.bucket_offset.get(buckets), cursor, self.sorted.get(capacity))
        elif kernel == "grid_sort":
            launcher.launch(kernel, k, buckets, self.bucket_offset.get(buckets),
                            self.bucket_count.get(buckets), np.uint32(buckets),
                            self.sorted.get(capacity), pos, motion,
                            self.sorted_pos.get(capacity), self.sorted_motion.get(capacity))
        else:
            launcher.launch(kernel, k, count, pos, motion, death, pair_accel, params, n, step,
                            mask, self.bucket_offset.get(buckets),
                            self.bucket_count.get(buckets), self.sorted.get(capacity),
                            self.sorted_pos.get(capacity), self.sorted_motion.get(capacity))
