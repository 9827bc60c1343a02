/* The approximate "splat" renderer's device half: particles deposited on a grid.
 *
 * Method (the host half is particles/render_splat.py). The image of render.cl is
 *     I(p) = exposure * sum_i K(p - x_i),  K(r) = (epsilon - |r|)+ (smooth) or [|r| < epsilon]
 * (cloudy), sampled at the pixel centres p. The splat renderer instead
 *   1. deposits every live particle with finite x, y onto a regular grid of spacing
 *      h = k pixels (k >= 1 an integer) whose nodes sit on pixel centres (node
 *      (P, P) on pixel (0, 0); the P-node margin reaches past the image by more than
 *      epsilon + h), by bilinear (cloud-in-cell) weights: this kernel;
 *   2. convolves the grid with K sampled at the node offsets (numpy FFT on the host);
 *   3. reads the pixels off the nodes (k == 1) or interpolates them bilinearly (k > 1).
 * For k == 1 each particle's contribution to pixel p is the bilinear interpolation at
 * x_i of the sampled K(p - .), so K being 1-Lipschitz (smooth) bounds its error by
 * exposure * h / sqrt(2) (measured worst case 0.25 h); with k > 1 the interpolation of
 * step 3 adds as much again (measured worst 0.75 h). Relative to one particle's peak
 * exposure * epsilon that is 0.25 / (epsilon in pixels) for k == 1. Cloudy's indicator
 * is not continuous: a pixel near a disc edge can be off by a whole exposure per
 * particle, which only averages out where many particles overlap.
 *
 * Determinism: a particle's grid position is quantised to 1/2^15 of a cell (at most
 * 1.5e-5 h from where it is) and its four weights are integers in units of 2^-30
 * particles that sum to exactly 2^30; the grid sums them in 64-bit integers, which is
 * associative, so the grid (and the image, computed from it by the same host code) is
 * bit for bit the same whatever the order of the particles or of the additions.
 * A cell overflows only past 2^33 particles.
 *
 * Two ways to add, chosen by the host:
 *   DEPOSIT_ATOMIC: one particle per work item, 64-bit atomic adds into one grid
 *                   (needs cl_khr_int64_base_atomics; for GPUs);
 *   otherwise:      work item t deposits particles [t * per_item, (t + 1) * per_item)
 *                   into its own copy of the grid, without atomics (CPUs: a handful of
 *                   work items, one per core, each streaming its range); sum_copies
 *                   then adds the copies.
 *
 * Every view quantity is a kernel argument; compile-time options are DEPOSIT_ATOMIC and
 * the shared PRECISION_DOUBLE / HAS_LIFETIME of common.h.
 */
#include "common.h"

/* The grid coordinates below must round the same way on every run and build. */
#pragma OPENCL FP_CONTRACT OFF

#ifdef DEPOSIT_ATOMIC
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#define ADD(cell, value) atom_add((volatile __global long *)(cell), (value))
#else
#define ADD(cell, value) (*(cell) += (value))
#endif

/* Sub-cell quantisation of a particle's position: its weights are products of two
 * integers in [0, SUB], so they are exact and sum to SUB * SUB = 2^30. */
#define SUB 32768

/* Particles [gid * per_item, min((gid + 1) * per_item, count)). A particle's grid
 * coordinates are gu = (x - cx) * inv_h + u_off (columns) and gv = -(y - cy) * inv_h +
 * v_off (rows), the host's offsets putting node (P, P) on pixel (0, 0). It is deposited
 * iff its cell lies inside the grid (0 <= gu < gw - 1, 0 <= gv < gh - 1; the margin
 * makes every particle that can reach a pixel centre pass); live particles with a
 * non-finite x or y are counted in nonfinite[] (one counter per work item, or
 * nonfinite[0] atomically), never deposited. */
__kernel void deposit(__global const real4 *particle_pos,
                      __global const int *particle_death,
                      const int frame,
                      const uint count,
                      const uint per_item,
                      const real cx,
                      const real cy,
                      const real inv_h,
                      const real u_off,
                      const real v_off,
                      const int gw,
                      const int gh,
                      __global long *grids,
                      __global uint *nonfinite)
{
    const uint gid = get_global_id(0);
    const ulong first = (ulong)gid * per_item;
    if (first >= count)
        return;
    const uint end = (uint)min((ulong)count, first + per_item);
#ifdef DEPOSIT_ATOMIC
    __global long *grid = grids;
#else
    __global long *grid = grids + (size_t)gid * (size_t)gw * (size_t)gh;
#endif
    uint bad = 0;
    for (uint i = (uint)first; i < end; ++i) {
        if (!PARTICLE_ALIVE(particle_death, i, frame))
            continue;
        const real4 p = particle_pos[i];
        if (!isfinite(p.x) || !isfinite(p.y)) {
            ++bad;
            continue;
        }
        const real gu = (p.x - cx) * inv_h + u_off;
        const real gv = -(p.y - cy) * inv_h + v_off;
        /* Negated so that an overflow to infinity (1e30 * inv_h) is rejected too. */
        if (!(gu >= R(0) && gu < (real)(gw - 1) && gv >= R(0) && gv < (real)(gh - 1)))
            continue;
        /* gu, gv >= 0, so truncation is floor (and much cheaper than floor() and
         * convert_int_rte() on PoCL, which halved the deposit's time); gu - i0 is exact
         * in binary floating point, and rounding it half up to 1/SUB gives an integer
         * in [0, SUB]. */
        const int i0 = min((int)gu, gw - 2);
        const int j0 = min((int)gv, gh - 2);
        const long qu = (long)(int)((gu - (real)i0) * R(SUB) + R(0.5));
        const long qv = (long)(int)((gv - (real)j0) * R(SUB) + R(0.5));
        __global long *cell = grid + (size_t)j0 * (size_t)gw + (size_t)i0;
        ADD(cell, (SUB - qu) * (SUB - qv));
        ADD(cell + 1, qu * (SUB - qv));
        ADD(cell + gw, (SUB - qu) * qv);
        ADD(cell + gw + 1, qu * qv);
    }
    if (bad) {
#ifdef DEPOSIT_ATOMIC
        atomic_add(&nonfinite[0], bad);
#else
        nonfinite[gid] = bad;
#endif
    }
}

/* grids[cell] += grids[c * cells + cell] for c in [1, copies): the per-work-item
 * copies of deposit summed into the first (integer adds: exact in any order). */
__kernel void sum_copies(__global long *grids, const uint copies, const uint cells)
{
    const uint gid = get_global_id(0);
    if (gid >= cells)
        return;
    long total = grids[gid];
    for (uint c = 1; c < copies; ++c)
        total += grids[(size_t)c * cells + gid];
    grids[gid] = total;
}
