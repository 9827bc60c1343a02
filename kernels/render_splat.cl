/* The approximate "splat" renderer's device half: particles deposited on a grid.
 *
 * Method (the host half is particles/render/splat.py). The image of render.cl is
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
 * locate finds each particle's cell and weights; scatter adds them, one of two ways:
 *   DEPOSIT_ATOMIC: one particle per work item, 64-bit atomic adds into one grid
 *                   (needs cl_khr_int64_base_atomics; for GPUs);
 *   otherwise:      work item t adds particles [t * per_item, (t + 1) * per_item)
 *                   into its own copy of the grid, without atomics (CPUs: a handful of
 *                   work items, one per core, each streaming its range); sum_copies
 *                   then adds the copies.
 *
 * It reads only the projection step's screen records (project.cl, camera.h): (u, v) in
 * pixels and w > 0 for a disc to draw (w < 0: a live particle with a non-finite
 * position, counted; w = 0: nothing).
 *
 * Every view quantity is a kernel argument; compile-time options are DEPOSIT_ATOMIC,
 * SPLAT_FLOAT_GRID, TINT_CHANNELS and the shared PRECISION_DOUBLE of common.h.
 */
#include "lanes.h"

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

/* locate's codes for a particle that is not deposited. A real cell index is below
 * gw * gh, which the host keeps under SKIPPED. */
#define SKIPPED 0xffffffffu
#define NONFINITE 0xfffffffeu

/* TINT_CHANNELS (1 or 3): particles are weighted per channel by the tint pass
 * (tint.cl), each weight in [0, 1] quantised by locate to TINT_ONE levels (at most
 * 1 / 2046 of a particle's contribution off) and packed 10 bits a channel into one uint;
 * scatter adds a particle's four cell weights times its level into each channel, in
 * units of 2^-30 / TINT_ONE particles, so a cell overflows only past 2^23 full-weight
 * particles. The channels of a node are interleaved (node n's channel c at n * PLANES +
 * c): a particle's adds land in the same cache lines as one channel's would, where
 * separate planes measured 5x the grey deposit on PoCL. sum_copies (SPLAT_FLOAT_GRID)
 * writes them out as planes stacked like rows (channel c's row r is row c * gh + r),
 * what the host's FFT reads. */
#ifndef TINT_CHANNELS
#define TINT_CHANNELS 0
#endif
#if TINT_CHANNELS == 3
#define PLANES 3
#else
#define PLANES 1
#endif
#define TINT_ONE 1023
#define TINT_BITS 10

#if TINT_CHANNELS > 0
inline uint pack_tint(real4 t)
{
    uint out = (uint)(int)(t.x * R(TINT_ONE) + R(0.5));
#if TINT_CHANNELS == 3
    out |= (uint)(int)(t.y * R(TINT_ONE) + R(0.5)) << TINT_BITS;
    out |= (uint)(int)(t.z * R(TINT_ONE) + R(0.5)) << (2 * TINT_BITS);
#endif
    return out;
}
#endif

/* One work item per particle: where it is deposited, as (index of the top-left node of
 * its cell, qu << 16 | qv), qu and qv its position within the cell in units of 1/SUB;
 * or (NONFINITE, 0) for a live particle with a non-finite position, (SKIPPED, 0) for a
 * slot with nothing to draw or one whose cell is not inside the grid.
 *
 * The grid coordinates are gu = u * inv_k + margin (columns) and gv = v * inv_k + margin
 * (rows), node (margin, margin) on pixel (0, 0); the cell must satisfy 0 <= gu < gw - 1,
 * 0 <= gv < gh - 1 (the margin makes every particle that can reach a pixel centre pass).
 *
 * Split from the adding (scatter) because PoCL runs this data-parallel loop far
 * faster than the same arithmetic inside scatter's serial one (measured: locate plus
 * scatter take a third of the time of one fused serial kernel on random positions). */
/* One particle's locate (the whole kernel for LANES == 1, the tail group otherwise). */
inline uint2 locate_one(__global const real4 *particle_screen, const uint i, const real inv_k,
                        const real margin, const int gw, const int gh)
{
    uint2 out = (uint2)(SKIPPED, 0u);
    const real4 sp = particle_screen[i];
    if (sp.w > R(0)) {
        const real gu = sp.x * inv_k + margin;
        const real gv = sp.y * inv_k + margin;
        if (gu >= R(0) && gu < (real)(gw - 1) && gv >= R(0) && gv < (real)(gh - 1)) {
            /* (An overflow to infinity fails the test above.) gu, gv >= 0, so truncation
             * is floor (much cheaper than floor() and convert_int_rte() on PoCL); gu - i0
             * is exact in binary floating point, and rounding it half up to 1/SUB gives
             * an integer in [0, SUB]. */
            const int i0 = min((int)gu, gw - 2);
            const int j0 = min((int)gv, gh - 2);
            const uint qu = (uint)(int)((gu - (real)i0) * R(SUB) + R(0.5));
            const uint qv = (uint)(int)((gv - (real)j0) * R(SUB) + R(0.5));
            out = (uint2)((uint)j0 * (uint)gw + (uint)i0, (qu << 16) | qv);
        }
    } else if (sp.w < R(0)) {
        out.x = NONFINITE;
    }
    return out;
}

/* LANES > 1 (CPUs, lanes.h): a work item locates LANES consecutive particles, one per
 * vector lane, with the same IEEE operations in the same order as locate_one (so the
 * same bits). Conversions are __builtin_convertvector, clang's lane-wise fptosi /
 * sitofp: the truncation and exact widening that the scalar casts are, inline where
 * convert_intN is an out-of-line call on PoCL 3.0; lanes outside the grid convert 0
 * instead of their coordinate (no out-of-range conversion). A group that straddles
 * count goes lane by lane. */
#if LANES > 1
#ifdef PRECISION_DOUBLE
typedef LANE_CAT(long, LANES) lane_cmp;
#else
typedef lane_int lane_cmp;
#endif
#define TO_INT(v) __builtin_convertvector((v), lane_int)
#define TO_REAL(v) __builtin_convertvector((v), lane)
#define TO_CMP(v) __builtin_convertvector((v), lane_cmp)
#define FROM_CMP(v) __builtin_convertvector((v), lane_int)
#define AS_UINT(v) LANE_CAT(as_uint, LANES)(v)
#define LANE_MIN(a, b) ((a) < (b) ? (a) : (b))
/* where and weights interleaved (w0 q0 w1 q1 ...): LANES uint2 as uint16 chunks. */
#if LANES == 4
#define STORE_CELLS(dst, a, b) \
    (*(__global uint8 *)(dst) = ((uint8)((a), (b))).s04152637)
#elif LANES == 8
#define STORE_CELLS(dst, a, b) \
    (*(__global uint16 *)(dst) = ((uint16)((a), (b))).s08192a3b4c5d6e7f)
#else
#define STORE_CELLS(dst, a, b)                                                      \
    do {                                                                            \
        ((__global uint16 *)(dst))[0] = ((uint16)((a).lo, (b).lo)).s08192a3b4c5d6e7f; \
        ((__global uint16 *)(dst))[1] = ((uint16)((a).hi, (b).hi)).s08192a3b4c5d6e7f; \
    } while (0)
#endif
#endif

__kernel void locate(__global const real4 *particle_screen,
                     const uint count,
                     const real inv_k,
                     const real margin,
                     const int gw,
                     const int gh,
                     __global uint2 *cells,
                     __global const real4 *particle_tint,
                     __global uint *tints)
{
#if LANES == 1
    const uint i = get_global_id(0);
    if (i >= count)
        return;
    cells[i] = locate_one(particle_screen, i, inv_k, margin, gw, gh);
#if TINT_CHANNELS > 0
    tints[i] = pack_tint(particle_tint[i]);
#endif
#else
    const uint base = get_global_id(0) * LANES;
    if (base >= count)
        return;
#if TINT_CHANNELS > 0
    /* The tint pass wrote every slot (zero where nothing is drawn). */
    for (uint i = base; i < min(count, base + LANES); ++i)
        tints[i] = pack_tint(particle_tint[i]);
#endif
    if (count - base < LANES) {
        for (uint i = base; i < count; ++i)
            cells[i] = locate_one(particle_screen, i, inv_k, margin, gw, gh);
        return;
    }
    const pvec sp = pload(particle_screen, base);
    const lane gu = sp.x * inv_k + margin;
    const lane gv = sp.y * inv_k + margin;
    const lane_mask drawn = LANE_MASK(sp.w > R(0));
    const lane_mask inside = drawn & (gu >= R(0)) & (gu < (real)(gw - 1)) & (gv >= R(0)) &
                             (gv < (real)(gh - 1));
    /* Outside lanes convert 0 (their results are replaced below). */
    const lane gu_in = inside ? gu : R(0);
    const lane gv_in = inside ? gv : R(0);
    const lane_int i0 = LANE_MIN(TO_INT(gu_in), gw - 2);
    const lane_int j0 = LANE_MIN(TO_INT(gv_in), gh - 2);
    const lane_uint qu = AS_UINT(TO_INT((gu_in - TO_REAL(i0)) * R(SUB) + R(0.5)));
    const lane_uint qv = AS_UINT(TO_INT((gv_in - TO_REAL(j0)) * R(SUB) + R(0.5)));
    const lane_int in = FROM_CMP(inside), bad = FROM_CMP(LANE_MASK(sp.w < R(0)));
    const lane_uint where = in ? AS_UINT(j0) * (uint)gw + AS_UINT(i0)
                               : (bad ? (lane_uint)NONFINITE : (lane_uint)SKIPPED);
    const lane_uint weights = in ? (qu << 16) | qv : (lane_uint)0u;
    STORE_CELLS(cells + base, where, weights);
#endif
}

/* scatter's serial loop (CPUs) waits on cache misses into the grid, which a copy
 * of the image's size does not fit: the cell SPLAT_PREFETCH particles ahead is
 * prefetched, its two rows (measured on two-forces 1024^2, 2-core PoCL: scatter
 * 6.6 - 8.2 ms without, 5.5 - 5.9 with 32; 16 and 64 about the same). __builtin_prefetch
 * takes a generic pointer: the address goes through an integer (one address space on a
 * CPU). A hint only: the sums are unchanged. */
/* SPLAT_PREFETCH (the distance; particles.tuning sets 32 for PoCL's CPU device, where it
 * was measured, and nothing elsewhere: Oclgrind, for one, has no prefetch). */
#if defined(DEPOSIT_ATOMIC) && defined(SPLAT_PREFETCH)
#undef SPLAT_PREFETCH
#endif

/* Adds the located particles [gid * per_item, min((gid + 1) * per_item, count)) into the
 * grid (DEPOSIT_ATOMIC: the one grid, per_item 1; else work item gid's own copy) and
 * counts the non-finite ones (nonfinite[0] atomically, or nonfinite[gid]). */
__kernel void scatter(__global const uint2 *cells,
                      const uint count,
                      const uint per_item,
                      const int gw,
                      const uint grid_cells,
                      __global long *grids,
                      __global uint *nonfinite,
                      __global const uint *tints)
{
    const uint gid = get_global_id(0);
    const ulong first = (ulong)gid * per_item;
    if (first >= count)
        return;
    const uint end = (uint)min((ulong)count, first + per_item);
#ifdef DEPOSIT_ATOMIC
    __global long *grid = grids;
#else
    __global long *grid = grids + (size_t)gid * (size_t)grid_cells;
#endif
    uint bad = 0;
    for (uint i = (uint)first; i < end; ++i) {
#ifdef SPLAT_PREFETCH
        if (i + SPLAT_PREFETCH < end) {
            const uint ahead = cells[i + SPLAT_PREFETCH].x;
            if (ahead < NONFINITE) {
                __builtin_prefetch((const void *)(size_t)(grid + ahead), 1);
                __builtin_prefetch((const void *)(size_t)(grid + ahead + gw), 1);
            }
        }
#endif
        const uint2 c = cells[i];
        if (c.x >= NONFINITE) {
            bad += c.x == NONFINITE;
            continue;
        }
        const long qu = (long)(c.y >> 16);
        const long qv = (long)(c.y & 0xffffu);
        __global long *cell = grid + (size_t)c.x * PLANES;
#if TINT_CHANNELS == 0
        ADD(cell, (SUB - qu) * (SUB - qv));
        ADD(cell + 1, qu * (SUB - qv));
        ADD(cell + gw, (SUB - qu) * qv);
        ADD(cell + gw + 1, qu * qv);
#else
        const uint packed = tints[i];
        const long w00 = (SUB - qu) * (SUB - qv), w10 = qu * (SUB - qv);
        const long w01 = (SUB - qu) * qv, w11 = qu * qv;
        __global long *below = cell + (size_t)gw * PLANES;
        for (int ch = 0; ch < TINT_CHANNELS; ++ch) {
            const long level = (long)((packed >> (TINT_BITS * ch)) & TINT_ONE);
            ADD(cell + ch, w00 * level);
            ADD(cell + PLANES + ch, w10 * level);
            ADD(below + ch, w01 * level);
            ADD(below + PLANES + ch, w11 * level);
        }
#endif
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
 * copies of scatter summed into the first (integer adds: exact in any order).
 * SPLAT_FLOAT_GRID (devices with fp64): the sums go, converted to double (round to
 * nearest, as the host's conversion), to row * pitch + col of float_grid instead, the
 * zero-padded rows the host's FFT reads as they come (one pass fewer on the host). A 2-D
 * range (col, row): no division per cell. */
#ifdef SPLAT_FLOAT_GRID
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
__kernel void sum_copies(__global const long *grids, const uint copies, const uint cells,
                         const uint gw, const uint pitch, __global double *float_grid)
{
    const uint col = get_global_id(0), row = get_global_id(1);
    if (col >= gw)
        return;
    const uint gh = get_global_size(1);
    const size_t gid = ((size_t)row * gw + col) * PLANES;
    for (int ch = 0; ch < PLANES; ++ch) {
        long total = grids[gid + ch];
        for (uint c = 1; c < copies; ++c)
            total += grids[(size_t)c * cells + gid + ch];
        float_grid[((size_t)ch * gh + row) * pitch + col] = (double)total;
    }
}
#else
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
#endif
