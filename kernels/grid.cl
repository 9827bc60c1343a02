/* Neighbours through a uniform grid of spatial hashing (the paper's future work 6.1), for
 * boids with a perception radius (particles/forces/boids.py; BOIDS_GRID) and any later
 * neighbour force.
 *
 * Cells are cubes of side h = max(radius, separationRadius) (from force_params); a
 * particle's cell is floor(p / h), and cells hash into a table of `mask + 1` buckets (a
 * power of two; the host sizes it from the slots). Per evaluation:
 *   grid_count    each live slot's bucket (particle_bucket), and the buckets' counts;
 *   grid_scan     the counts' exclusive prefix sums (one work-group): where each bucket's
 *                 slots start in grid_sorted;
 *   grid_scatter  each live slot into its bucket's range (atomics: any order);
 *   grid_sort     each bucket's range sorted by slot, so that every sum below is taken in
 *                 one order, and a run is the same bits every time; then the bucket's
 *                 positions and motions copied in that order (grid_pos, grid_motion),
 *                 so that the neighbour loop reads each cell's particles contiguously
 *                 instead of gathering them from all over the slots;
 *   grid_boids    per particle, the buckets of the 27 cells around its own, each bucket
 *                 once (hashing may put several of those cells in one bucket: visiting
 *                 it once counts each of its particles once), whose particles within
 *                 `radius` give cohesion and alignment, within separationRadius
 *                 separation. Every particle within `radius` lies in one of the 27
 *                 cells, so in one of those buckets; particles of other cells that share
 *                 a bucket are farther than a cell and fail the distance test.
 * The cost is particles x neighbours, not particles squared. Its acceleration is added
 * to particle_pair_accel (GRID_ADDS: after pairwise.cl's n-body) or written there.
 */
#include "common.h"

#define BOIDS_COHESION 0
#define BOIDS_SEPARATION 1
#define BOIDS_ALIGNMENT 2
#define BOIDS_RADIUS 3
#define BOIDS_PERCEPTION 4
#define GRID_NONE 0xffffffffu
/* Cell coordinates are clamped here (a particle that far away shares the outer cells). */
#define GRID_CLAMP R(1.0e9)

/* A particle's velocity from its position p and motion m (Verlet: its previous position). */
#ifdef VELOCITY_FROM_PREV
#define VELOCITY(m, p) (((p) - (m)) / dt_prev)
#else
#define VELOCITY(m, p) (m)
#endif

inline real grid_inv_h(__constant const real *force_params)
{
    const real h = fmax(force_params[BOIDS_PARAMS + BOIDS_PERCEPTION],
                        force_params[BOIDS_PARAMS + BOIDS_RADIUS]);
    return R(1) / h;
}

inline int grid_coord(real x, real inv_h)
{
    return (int)floor(fmin(fmax(x * inv_h, -GRID_CLAMP), GRID_CLAMP));
}

inline uint grid_bucket(int cx, int cy, int cz, uint mask)
{
    return hash_u32((uint)cx * 0x9e3779b1u ^ hash_u32((uint)cy * 0x85ebca77u ^
                                                       hash_u32((uint)cz * 0xc2b2ae3du))) & mask;
}

__kernel void grid_count(__global const real4 *particle_pos,
                         __global const int *particle_death,
                         __constant const real *force_params,
                         const uint count,
                         const step_params step,
                         const uint mask,
                         __global uint *bucket_count,
                         __global uint *particle_bucket,
                         __global real4 *particle_pair_accel)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    const int frame = step.frame;
    if (!PARTICLE_ALIVE(particle_death, gid, frame)) {
        particle_bucket[gid] = GRID_NONE;
#ifndef GRID_ADDS
        particle_pair_accel[gid] = (real4)(R(0));  /* grid_boids visits live slots only */
#endif
        return;
    }
    const real inv_h = grid_inv_h(force_params);
    const real4 p = particle_pos[gid];
    const uint b = grid_bucket(grid_coord(p.x, inv_h), grid_coord(p.y, inv_h),
                               grid_coord(p.z, inv_h), mask);
    particle_bucket[gid] = b;
    atomic_inc(&bucket_count[b]);
}

/* One work-group: each work item sums a contiguous run of buckets, the work-group scans
 * the runs' sums in local memory, then each item writes its run's offsets. */
__kernel void grid_scan(__global const uint *bucket_count,
                        const uint buckets,
                        __global uint *bucket_offset,
                        __local uint *sums)
{
    const uint lid = get_local_id(0), ls = get_local_size(0);
    const uint per = (buckets + ls - 1) / ls;
    const uint lo = min(lid * per, buckets), hi = min(lo + per, buckets);
    uint total = 0;
    for (uint k = lo; k < hi; ++k)
        total += bucket_count[k];
    sums[lid] = total;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) {
        uint running = 0;
        for (uint k = 0; k < ls; ++k) {
            const uint s = sums[k];
            sums[k] = running;
            running += s;
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint running = sums[lid];
    for (uint k = lo; k < hi; ++k) {
        bucket_offset[k] = running;
        running += bucket_count[k];
    }
}

__kernel void grid_scatter(__global const uint *particle_bucket,
                           const uint count,
                           __global const uint *bucket_offset,
                           __global uint *bucket_cursor,
                           __global uint *grid_sorted)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    const uint b = particle_bucket[gid];
    if (b == GRID_NONE)
        return;
    grid_sorted[bucket_offset[b] + atomic_inc(&bucket_cursor[b])] = gid;
}

__kernel void grid_sort(__global const uint *bucket_offset,
                        __global const uint *bucket_count,
                        const uint buckets,
                        __global uint *grid_sorted,
                        __global const real4 *particle_pos,
                        __global const real4 *particle_motion,
                        __global real4 *grid_pos,
                        __global real4 *grid_motion)
{
    const uint b = get_global_id(0);
    if (b >= buckets)
        return;
    __global uint *run = grid_sorted + bucket_offset[b];
    const uint n = bucket_count[b];
    for (uint k = 1; k < n; ++k) {
        const uint x = run[k];
        uint m = k;
        while (m > 0 && run[m - 1] > x) {
            run[m] = run[m - 1];
            --m;
        }
        run[m] = x;
    }
    for (uint k = 0; k < n; ++k) {
        const uint j = run[k];
        grid_pos[bucket_offset[b] + k] = particle_pos[j];
        grid_motion[bucket_offset[b] + k] = particle_motion[j];
    }
}

__kernel void grid_boids(__global const real4 *particle_pos,
                         __global const real4 *particle_motion,
                         __global const int *particle_death,
                         __global real4 *particle_pair_accel,
                         __constant const real *force_params,
                         const uint count,
                         const step_params step,
                         const uint mask,
                         __global const uint *bucket_offset,
                         __global const uint *bucket_count,
                         __global const uint *grid_sorted,
                         __global const real4 *grid_pos,
                         __global const real4 *grid_motion)
{
    /* Work item g takes the g-th live particle in the grid's order (its slot is
     * grid_sorted[g]), so that neighbouring work items read the same cells. The live
     * particles are the buckets' total; dead slots' accelerations were zeroed by
     * grid_count (or written by pairwise.cl first, with GRID_ADDS). */
    const uint g = get_global_id(0);
    const uint live = bucket_offset[mask] + bucket_count[mask];
    if (g >= count || g >= live)
        return;
    const real dt_prev = step.dt_prev;
    const uint slot = grid_sorted[g];
    const real inv_h = grid_inv_h(force_params);
    const real radius = force_params[BOIDS_PARAMS + BOIDS_PERCEPTION];
    const real sep = force_params[BOIDS_PARAMS + BOIDS_RADIUS];
    const real r2 = radius * radius, s2 = sep * sep;
    const real4 pi = grid_pos[g];
    const real4 vi = VELOCITY(grid_motion[g], pi);
    const int cx = grid_coord(pi.x, inv_h), cy = grid_coord(pi.y, inv_h),
              cz = grid_coord(pi.z, inv_h);
    real4 centroid = (real4)(R(0)), mean_v = (real4)(R(0)), push = (real4)(R(0));
    int seen = 0, visited = 0;
    uint bucket_seen[27];
    for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx) {
                const uint b = grid_bucket(cx + dx, cy + dy, cz + dz, mask);
                int again = 0;
                for (int q = 0; q < visited; ++q)
                    again |= bucket_seen[q] == b;
                if (again)
                    continue;
                bucket_seen[visited++] = b;
                const uint start = bucket_offset[b], n = bucket_count[b];
                for (uint k = start; k < start + n; ++k) {
                    if (k == g)
                        continue;
                    const real4 pj = grid_pos[k];
                    const real4 r = (real4)(pj.x - pi.x, pj.y - pi.y, pj.z - pi.z, R(0));
                    const real d2 = r.x * r.x + r.y * r.y + r.z * r.z;
                    if (d2 < r2) {
                        centroid += (real4)(pj.x, pj.y, pj.z, R(0));
                        const real4 vj = VELOCITY(grid_motion[k], pj);
                        mean_v += (real4)(vj.x, vj.y, vj.z, R(0));
                        seen += 1;
                    }
                    if (d2 < s2)
                        push -= r;
                }
            }
    real4 a = push * force_params[BOIDS_PARAMS + BOIDS_SEPARATION];
    if (seen > 0) {
        const real inv = R(1) / (real)seen;
        a += (centroid * inv - pi) * force_params[BOIDS_PARAMS + BOIDS_COHESION];
        a += (mean_v * inv - vi) * force_params[BOIDS_PARAMS + BOIDS_ALIGNMENT];
    }
    a.w = R(0);
#ifdef GRID_ADDS
    particle_pair_accel[slot] += a;
#else
    particle_pair_accel[slot] = a;
#endif
}
