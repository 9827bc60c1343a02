"""The neighbour grid on the host side: its buffers and its launches (kernels/grid.cl).

Boids with a perception radius find their neighbours through a uniform grid of spatial
hashing: a table of buckets, a power of two at least as large as the slots (a load of
at most one particle per bucket on average), rebuilt at every evaluation of the pairwise
forces. The table grows with the particle buffers, never per frame.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyopencl as cl

from particles.runtime.launch import GrowingBuffer

if TYPE_CHECKING:
    from particles.simulation import Simulation

#: The smallest table of buckets.
MIN_BUCKETS = 1024
#: Bytes the grid takes per particle slot: its bucket and its place in the sorted
#: order, its position and motion in that order (two real4, counted at float64), and
#: (at most two buckets a slot) each bucket's count, offset and cursor.
BYTES_PER_SLOT = 8 + 2 * 32 + 2 * 12


def buckets_for(capacity: int) -> int:
    """The table's size for ``capacity`` slots: a power of two >= capacity."""
    return max(MIN_BUCKETS, 1 << max(0, capacity - 1).bit_length())


class NeighbourGrid:
    """The grid's buffers for one simulation, and the five launches of one evaluation."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        ctx = sim.runtime.context
        self.particle_bucket = GrowingBuffer(ctx, 4)
        self.sorted = GrowingBuffer(ctx, 4)
        self.bucket_count = GrowingBuffer(ctx, 4)
        self.bucket_offset = GrowingBuffer(ctx, 4)
        self.bucket_cursor = GrowingBuffer(ctx, 4)
        real4 = 4 * sim.system.integration.real_bytes
        self.sorted_pos = GrowingBuffer(ctx, real4)
        self.sorted_motion = GrowingBuffer(ctx, real4)

    @property
    def buckets(self) -> int:
        return buckets_for(self.sim.state.capacity)

    def _positions(self, at: str):
        s = self.sim.state
        if at == "stage_pos":
            return s.particle_stage_pos, s.particle_stage_vel
        return s.particle_pos, s.particle_motion

    def run(self, kernel: str, at: str, frame: int | None = None) -> None:
        """One of grid.cl's launches of an evaluation at the positions ``at``."""
        sim = self.sim
        launcher = sim.launcher
        count, buckets = sim.count, self.buckets
        mask = np.uint32(buckets - 1)
        step = sim._step(frame)
        pos, motion = self._positions(at)
        k = sim.kernel("grid.cl", kernel)
        if kernel == "grid_count":
            table = self.bucket_count.get(buckets)
            launcher.fill(table, np.uint32(0), buckets * 4)
            launcher.launch(kernel, k, count, pos, sim.state.particle_death, sim.params_buffer,
                            np.uint32(count), step, mask, table,
                            self.particle_bucket.get(sim.state.capacity),
                            sim.state.particle_pair_accel)
        elif kernel == "grid_scan":
            wg = sim.runtime.work_group_size
            launcher.launch_shaped(kernel, k, (wg,), (wg,), self.bucket_count.get(buckets),
                                   np.uint32(buckets), self.bucket_offset.get(buckets),
                                   cl.LocalMemory(4 * wg))
        elif kernel == "grid_scatter":
            cursor = self.bucket_cursor.get(buckets)
            launcher.fill(cursor, np.uint32(0), buckets * 4)
            launcher.launch(kernel, k, count, self.particle_bucket.get(sim.state.capacity),
                            np.uint32(count), self.bucket_offset.get(buckets), cursor,
                            self.sorted.get(sim.state.capacity))
        elif kernel == "grid_sort":
            cap = sim.state.capacity
            launcher.launch(kernel, k, buckets, self.bucket_offset.get(buckets),
                            self.bucket_count.get(buckets), np.uint32(buckets),
                            self.sorted.get(cap), pos, motion, self.sorted_pos.get(cap),
                            self.sorted_motion.get(cap))
        else:
            launcher.launch(kernel, k, count, pos, motion, sim.state.particle_death,
                            sim.state.particle_pair_accel, sim.params_buffer, np.uint32(count),
                            step, mask, self.bucket_offset.get(buckets),
                            self.bucket_count.get(buckets), self.sorted.get(sim.state.capacity),
                            self.sorted_pos.get(sim.state.capacity),
                            self.sorted_motion.get(sim.state.capacity))
