/* The exact rasteriser of the paper's section 3.5 renderer: every pixel centre within
 * a particle's disc gets the mode's profile times the particle's weight per channel,
 * summed over the particles, into a CHANNELS-plane image (1 grey, 3 colour).
 *
 * It reads only the projection step's screen records (project.cl, camera.h): per slot
 * (u, v, depth, radius), u the column and v the row in pixels (pixel centres at
 * integers, row 0 at the top), w > 0 a disc to draw, w = 0 nothing, w < 0 a live
 * particle with a non-finite position (counted, skipped); and, with TINT_CHANNELS, the
 * tint pass's weights (tint.cl: colour, ramp and fade, each in [0, 1]). Discs have the
 * radius rad (an argument: an orthographic camera) or their own (ENTRY_RADIUS: a
 * perspective one). A particle at distance d < rad pixels from a pixel centre adds
 * exposure (RENDER_CLOUDY) or exposure * epsilon * (1 - d / rad) (RENDER_SMOOTH, i.e.
 * exposure * (epsilon - d) in scene units at the particle) times its weight in each
 * channel (1 untinted).
 *
 * Not pixels x particles: particles are first binned into TILE_SIZE x TILE_SIZE pixel
 * tiles (bin_particles, counting then filling per-tile particle lists; the host scans the
 * counts into offsets), then one work-group per tile sums over its own list only
 * (gather). The cost is particles x tiles touched plus pixels x particles near them.
 * The host may split the particles into chunks to bound the lists' memory.
 *
 * Determinism: the fill order of the tile lists depends on atomics, so the per-pixel
 * sum is accumulated in 64-bit fixed point, where addition is associative and the
 * result is the same whatever the order (and whatever the chunking by the host).
 *   cloudy: the accumulator counts hits exactly; the host scales by exposure.
 *   smooth: each hit adds round((rad - d) / rad * 2^30), a weight in [0, 1] in units of
 *           2^-30 (9.3e-10) of the largest possible contribution exposure * epsilon,
 *           so at most 4.7e-10 of it is lost to rounding per hit; the float32 weight
 *           itself is only good to 2^-24 relative. The host scales by
 *           exposure * epsilon / 2^30. Normalising by the radius (not by a fixed
 *           absolute unit) keeps the resolution relative, so tiny epsilons or exposures
 *           never round to zero. A pixel overflows only past 2^33 full-weight hits.
 *
 * Every view quantity (radius, sizes) is a kernel argument; compile-time options are
 * RENDER_SMOOTH or RENDER_CLOUDY (the mode's define, particles/render/modes.py),
 * TILE_SIZE, PIXEL_VEC, TINT_CHANNELS, ENTRY_RADIUS, DEPTH_OF_FIELD, DEPTH_PASS and the shared PRECISION_DOUBLE of common.h.
 *
 * DEPTH_OF_FIELD (with ENTRY_RADIUS): the projection widened each disc from its
 * pinhole radius r to r_new (camera.h's camera_defocus); every hit is weighted by
 * (r / r_new)^2, which keeps a particle's light: both profiles are the disc's shape
 * scaled to its radius (cloudy flat, smooth a cone of peak exposure * epsilon), so
 * their sums over the pixels grow as the radius squared. bin_particles finds r as the
 * projection did, radius_depth / depth (radius_depth: camera.h's sf), so a disc the
 * lens left alone has weight 1 exactly and draws the bits it draws without the lens.
 */
#include "common.h"

/* The tile test in bin_particles and the distance test in gather must be compiled
 * the same way every time; contraction into fused multiply-adds is a compiler choice. */
#pragma OPENCL FP_CONTRACT OFF

#ifndef TILE_SIZE
#define TILE_SIZE 16
#endif

/* What a tile-list entry holds, by structure: always the particle's (u, v); with
 * ENTRY_RADIUS its own disc radius in pixels (a perspective camera: discs shrink with
 * depth; else every disc has the argument rad); with DEPTH_PASS its camera depth (the
 * depth image: gather with DEPTH_PASS); with DEPTH_OF_FIELD its light weight
 * (r / r_new)^2, in (0, 1]; with TINT_CHANNELS (1 or 3) its weights per channel from
 * the tint pass (tint.cl), each in [0, 1]. The image has CHANNELS planes: 3 for colour,
 * else 1. */
#ifndef TINT_CHANNELS
#define TINT_CHANNELS 0
#endif
#ifdef ENTRY_RADIUS
#define ENTRY_R 1
#else
#define ENTRY_R 0
#endif
#ifdef DEPTH_PASS
#define ENTRY_D 1
#else
#define ENTRY_D 0
#endif
#ifdef DEPTH_OF_FIELD
#ifndef ENTRY_RADIUS
#error "DEPTH_OF_FIELD needs ENTRY_RADIUS (a perspective camera)"
#endif
#define ENTRY_L 1
#else
#define ENTRY_L 0
#endif
#define ENTRY_LIGHT (2 + ENTRY_R + ENTRY_D)
#define ENTRY_TINT (2 + ENTRY_R + ENTRY_D + ENTRY_L)
/* OVER (some particles composited "over", particles/look.py): an entry also holds the
 * particle's alpha (the tint record's w: 0 for an "add" particle), then its depth and
 * its slot as sort keys (integer bits in the entry's reals, never used as numbers). */
#ifdef OVER
#if TINT_CHANNELS == 0
#error "OVER needs the tint pass's weights (TINT_CHANNELS)"
#endif
#define ENTRY_O 3
#else
#define ENTRY_O 0
#endif
#define ENTRY_ALPHA (ENTRY_TINT + TINT_CHANNELS)
#define ENTRY_KEY (ENTRY_ALPHA + 1)
#define ENTRY_REALS (ENTRY_TINT + TINT_CHANNELS + ENTRY_O)

#ifdef OVER
/* A depth's bits as an unsigned integer in the order of the depths (negative ones
 * flipped whole, positive ones with the sign bit set: the radix sort's usual map), so
 * that every value, inf and NaN included, has one place in a total order. */
#ifdef PRECISION_DOUBLE
typedef ulong key_t;
#define AS_KEY(x) as_ulong(x)
#define KEY_AS_REAL(k) as_double(k)
#define KEY_SIGN 0x8000000000000000UL
#else
typedef uint key_t;
#define AS_KEY(x) as_uint(x)
#define KEY_AS_REAL(k) as_float(k)
#define KEY_SIGN 0x80000000u
#endif
inline key_t depth_key(real z)
{
    const key_t b = AS_KEY(z);
    return (b & KEY_SIGN) ? ~b : (b | KEY_SIGN);
}
#endif
#if TINT_CHANNELS == 3
#define CHANNELS 3
#else
#define CHANNELS 1
#endif

#if !defined(RENDER_SMOOTH) && !defined(RENDER_CLOUDY)
#error "define RENDER_SMOOTH or RENDER_CLOUDY"
#endif

/* The fixed-point unit of one full-weight contribution: 2^30 for smooth (a weight in
 * [0, 1] then converts to a 32-bit int exactly and cheaply, vectorised even without
 * 64-bit conversions in the SIMD unit, before its 64-bit sum), 1 for cloudy (a hit
 * counts 1, exactly). A tinted hit (TINT_CHANNELS) is weighted, so it is 2^30 there
 * for cloudy too: the weight times the tint, in [0, 1], then in units of 2^-30; so is
 * a hit weighted by DEPTH_OF_FIELD's light. */
#if defined(RENDER_SMOOTH) || TINT_CHANNELS > 0 || defined(DEPTH_OF_FIELD)
#define FIXED_ONE R(1073741824.0)
#else
#define FIXED_ONE R(1)
#endif

/* One pass over slots [start, start + n): with fill == 0, count per tile the particles
 * whose disc may reach a pixel centre of the tile (tile_counts[tiles] also counts the
 * live particles with a non-finite position, which are skipped); with fill != 0,
 * append each such particle's (u, v) to its tiles' lists. Storing the screen position
 * rather than the slot lets gather stream its tile's entries in order instead of
 * fetching records scattered over the whole buffer, which is what limited it on CPUs
 * (and costs GPUs uncoalesced reads). Both passes run this same code, so they find
 * the same tiles; the fill still never writes past a tile's counted length.
 *
 * The disc test is padded by half a pixel plus a relative 1e-5 of the radius, so that
 * rounding differences with gather's test can only add a tile, never miss one (extra
 * tiles cost work, not correctness: gather tests every pair exactly). */
__kernel void bin_particles(__global const real4 *particle_screen,
                            const uint start,
                            const uint n,
                            const int w,
                            const int h,
                            const int tiles_x,
                            const int tiles,
                            const int fill,
                            __global uint *tile_counts,
                            __global uint *tile_cursor,
                            __global const uint *tile_offsets,
                            __global real *tile_list,
                            __global const real4 *particle_tint
#ifdef DEPTH_OF_FIELD
                            , const real radius_depth
#endif
                            )
{
    const uint gid = get_global_id(0);
    if (gid >= n)
        return;
    const real4 sp = particle_screen[start + gid];
    if (!(sp.w > R(0))) {
        if (sp.w < R(0) && !fill)
            atomic_inc(&tile_counts[tiles]);
        return;
    }
    const real u = sp.x, v = sp.y;
    const real rad = sp.w + R(0.5) + R(1e-5) * sp.w;
    /* The negated range test also rejects far particles whose u or v overflowed. */
    if (!(u + rad >= R(0) && u - rad <= (real)(w - 1) && v + rad >= R(0)
          && v - rad <= (real)(h - 1)))
        return;
    /* Clamp in floating point before converting: the conversion of an out-of-range
     * value to int is undefined. */
    const int c0 = (int)fmax(ceil(u - rad), R(0));
    const int c1 = (int)fmin(floor(u + rad), (real)(w - 1));
    const int r0 = (int)fmax(ceil(v - rad), R(0));
    const int r1 = (int)fmin(floor(v + rad), (real)(h - 1));
    const real rad2 = rad * rad;
    for (int ty = r0 / TILE_SIZE; ty <= r1 / TILE_SIZE; ++ty) {
        /* Distance from the particle to the tile's pixel-centre rectangle. */
        const real top = (real)(ty * TILE_SIZE);
        const real bottom = (real)min(ty * TILE_SIZE + TILE_SIZE - 1, h - 1);
        const real dy = fmax(fmax(top - v, v - bottom), R(0));
        for (int tx = c0 / TILE_SIZE; tx <= c1 / TILE_SIZE; ++tx) {
            const real left = (real)(tx * TILE_SIZE);
            const real right = (real)min(tx * TILE_SIZE + TILE_SIZE - 1, w - 1);
            const real dx = fmax(fmax(left - u, u - right), R(0));
            if (dx * dx + dy * dy > rad2)
                continue;
            const int tile = ty * tiles_x + tx;
            if (!fill) {
                atomic_inc(&tile_counts[tile]);
            } else {
                const uint slot = atomic_inc(&tile_cursor[tile]);
                if (slot < tile_counts[tile]) {
                    __global real *e =
                        tile_list + ENTRY_REALS * ((size_t)tile_offsets[tile] + slot);
                    e[0] = u;
                    e[1] = v;
#ifdef ENTRY_RADIUS
                    e[2] = sp.w;
#endif
#ifdef DEPTH_PASS
                    e[2 + ENTRY_R] = sp.z;
#endif
#ifdef DEPTH_OF_FIELD
                    /* The pinhole radius as camera.h computed it (sp.z is the z_c it
                     * divided by). A ratio within 2^-20 of 1 is a disc the lens left
                     * alone (a device whose vector and scalar divisions round
                     * differently), taken as 1 so that it draws exactly its pinhole
                     * bits; a disc really widened that little differs in light by
                     * under 2e-6, below the float32 projection's own error. */
                    const real ratio = fmin(radius_depth / sp.z / sp.w, R(1));
                    e[ENTRY_LIGHT] =
                        ratio > R(1) - R(9.5367431640625e-07) ? R(1) : ratio * ratio;
#endif
#if TINT_CHANNELS > 0
                    const real4 t = particle_tint[start + gid];
                    e[ENTRY_TINT] = t.x;
#if TINT_CHANNELS == 3
                    e[ENTRY_TINT + 1] = t.y;
                    e[ENTRY_TINT + 2] = t.z;
#endif
#endif
#ifdef OVER
                    e[ENTRY_ALPHA] = t.w;
                    e[ENTRY_KEY] = KEY_AS_REAL(depth_key(sp.z));
                    e[ENTRY_KEY + 1] = KEY_AS_REAL((key_t)(start + gid));
#endif
                }
            }
        }
    }
}

#ifdef OVER
/* The (depth, slot) key of an entry precedes another's: a total order (slots differ). */
inline int entry_before(__global const real *a, __global const real *b)
{
    const key_t da = AS_KEY(a[ENTRY_KEY]), db = AS_KEY(b[ENTRY_KEY]);
    return da < db || (da == db && AS_KEY(a[ENTRY_KEY + 1]) < AS_KEY(b[ENTRY_KEY + 1]));
}

/* OVER: each tile's list into sorted in front-to-back order (depth, then slot: a total
 * order, so the order, and the image, are the same whatever order the fill's atomics
 * left). One work-group per tile runs a bottom-up merge sort between the two buffers:
 * at run width w, each entry moves to its place in the merged pair of runs, its index in
 * its own run plus the number of the sibling run's entries before it (a binary search),
 * so no two entries land in one place and a pass needs no local memory; log2(n) passes
 * of n log(w) reads, where comparing every pair (a rank sort) cost n^2 and measured too
 * slow for the lists of wide smoke discs. The list ends in sorted whatever the number of
 * passes (a last copy where it ended in tile_list). tile_list is scratch afterwards. */
__kernel void sort_tiles(__global const uint *tile_counts,
                         __global const uint *tile_cursor,
                         __global const uint *tile_offsets,
                         __global real *tile_list,
                         __global real *sorted)
{
    const uint tile = get_group_id(0);
    const uint n = min(tile_counts[tile], tile_cursor[tile]);
    const uint lid = get_local_id(0), step = get_local_size(0);
    __global real *src = tile_list + ENTRY_REALS * (size_t)tile_offsets[tile];
    __global real *dst = sorted + ENTRY_REALS * (size_t)tile_offsets[tile];
    __global real *const target = dst;
    for (uint w = 1; w < n; w *= 2) {
        for (uint k = lid; k < n; k += step) {
            __global const real *e = src + ENTRY_REALS * (size_t)k;
            const uint run = k / w, first = run * w;
            const uint other = (run ^ 1u) * w;
            /* Entries of the sibling run [other, other + len) that precede e. */
            uint lo = 0, hi = other < n ? min(w, n - other) : 0;
            while (lo < hi) {
                const uint mid = (lo + hi) / 2;
                if (entry_before(src + ENTRY_REALS * (size_t)(other + mid), e))
                    lo = mid + 1;
                else
                    hi = mid;
            }
            __global real *out = dst + ENTRY_REALS * (size_t)(min(first, other) + (k - first) + lo);
            for (int r = 0; r < ENTRY_REALS; ++r)
                out[r] = e[r];
        }
        barrier(CLK_GLOBAL_MEM_FENCE);
        __global real *t = src;
        src = dst;
        dst = t;
    }
    if (src != target) {
        /* The last pass ended in tile_list (or there was none): copy to sorted. */
        for (uint k = lid; k < n * ENTRY_REALS; k += step)
            target[k] = src[k];
    }
}
#endif

/* PIXEL_VEC consecutive pixels of a row per work item, as one vector: CPU devices
 * (PoCL) run explicit vectors as SIMD, several times faster than pixel loops they
 * would have to vectorise themselves; GPUs take PIXEL_VEC 1 (plain scalars). The
 * arithmetic per lane is the same expression either way, so the image is too. */
#ifndef PIXEL_VEC
#define PIXEL_VEC 1
#endif
#if TILE_SIZE % PIXEL_VEC != 0
#error "TILE_SIZE must be a multiple of PIXEL_VEC"
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#ifdef PRECISION_DOUBLE
#define REAL_NAME double
#else
#define REAL_NAME float
#endif

#if PIXEL_VEC == 1
typedef real vreal;
typedef int vint;
typedef long vlong;
#define LANES R(0)
#define PICK(mask, value) ((mask) ? (value) : R(0))
#define CHOOSE(mask, a, b) ((mask) ? (a) : (b))
#define convert_vint_rte convert_int_rte
#define convert_vlong convert_long
#define STORE_LANES(v, out) ((out)[0] = (v))
#else
typedef CAT(REAL_NAME, PIXEL_VEC) vreal;
typedef CAT(int, PIXEL_VEC) vint;
typedef CAT(long, PIXEL_VEC) vlong;
#if PIXEL_VEC == 2
#define LANES ((vreal)(0, 1))
#elif PIXEL_VEC == 4
#define LANES ((vreal)(0, 1, 2, 3))
#elif PIXEL_VEC == 8
#define LANES ((vreal)(0, 1, 2, 3, 4, 5, 6, 7))
#elif PIXEL_VEC == 16
#define LANES ((vreal)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#else
#error "PIXEL_VEC must be 1, 2, 4, 8 or 16"
#endif
#define PICK(mask, value) select((vreal)R(0), (value), (mask))
#define CHOOSE(mask, a, b) select((b), (a), (mask))
#define convert_vint_rte CAT(CAT(convert_int, PIXEL_VEC), _rte)
#define convert_vlong CAT(convert_long, PIXEL_VEC)
#define STORE_LANES(v, out) CAT(vstore, PIXEL_VEC)((v), 0, (out))
#endif

/* One work-group per tile, (TILE_SIZE / PIXEL_VEC) x TILE_SIZE work items, each
 * summing the hits of its PIXEL_VEC pixels over the tile's list into the fixed-point
 * accumulator (kept across the host's chunks; each pixel has one owner, so no
 * atomics). Lanes beyond w or h compute but never write. Distances are in pixels. */
__kernel __attribute__((reqd_work_group_size(TILE_SIZE / PIXEL_VEC, TILE_SIZE, 1)))
void gather(__global const uint *tile_counts,
            __global const uint *tile_cursor,
            __global const uint *tile_offsets,
            __global const real *tile_list,
            const real rad_arg,
            const real inv_rad_arg,
            const int w,
            const int h,
            const int tiles_x,
#ifdef DEPTH_PASS
            __global real *depth)
#elif defined(OVER)
            const real scale,
            __global float *image,
            __global float *coverage)
#else
            __global long *accum)
#endif
{
    const int c0 = (int)get_group_id(0) * TILE_SIZE + (int)get_local_id(0) * PIXEL_VEC;
    const int r = (int)get_global_id(1);
    const int tile = (int)get_group_id(1) * tiles_x + (int)get_group_id(0);
    __global const real *entry = tile_list + ENTRY_REALS * (size_t)tile_offsets[tile];
    /* min() guards against a fill that found fewer entries than the count. */
    const uint n = min(tile_counts[tile], tile_cursor[tile]);
    /* This work item's pixel columns; the first and last again as scalars for the
     * segment test below. */
    const vreal cols = (vreal)((real)c0) + LANES;
    const real col_first = (real)c0;
    const real col_last = (real)(c0 + PIXEL_VEC - 1);
    const real row = (real)r;
#ifndef ENTRY_RADIUS
    const real rad = rad_arg, inv_rad = inv_rad_arg;
    const real rad2 = rad * rad;
#endif
#ifdef DEPTH_PASS
    vreal nearest = (vreal)(INFINITY);
#elif defined(OVER)
    /* Front to back: each hit adds its light times the transmittance of what is in
     * front of it, then an "over" hit lets 1 - alpha * profile of the light behind
     * through (premultiplied alpha; an "add" hit has alpha 0). The list is in one order
     * (sort_tiles), so this float sum is deterministic. */
    vreal trans = (vreal)(R(1));
    vreal light[CHANNELS];
    for (int c = 0; c < CHANNELS; ++c)
        light[c] = (vreal)(R(0));
#else
    vlong sum[CHANNELS];
    for (int c = 0; c < CHANNELS; ++c)
        sum[c] = (vlong)(0);
#endif
    for (uint k = 0; k < n; ++k) {
        __global const real *e = entry + ENTRY_REALS * (size_t)k;
        const real u = e[0];
        const real dv = e[1] - row;
        const real dv2 = dv * dv;
#ifdef ENTRY_RADIUS
        const real rad = e[2];
        const real rad2 = rad * rad;
#endif
#if !defined(DEPTH_PASS) && !defined(OVER)
#ifdef DEPTH_OF_FIELD
        const real unit = e[ENTRY_LIGHT] * FIXED_ONE;
#else
        const real unit = FIXED_ONE;
#endif
#endif
        /* Skip a particle whose disc misses this row, or this work item's segment of
         * it: exact (never skips a hit), since rounding is monotone, a lane's du is at
         * least the nearer end's and d2 >= du * du, dv2. */
        if (!(dv2 < rad2) || !(u - col_last < rad) || !(col_first - u < rad))
            continue;
        const vreal du = (vreal)(u) - cols;
        const vreal d2 = du * du + (vreal)(dv2);
#ifdef DEPTH_PASS
        nearest = CHOOSE(d2 < (vreal)(rad2), fmin(nearest, (vreal)(e[2 + ENTRY_R])), nearest);
#else
#ifdef RENDER_SMOOTH
#ifdef ENTRY_RADIUS
        const real inv_rad = R(1) / rad;  /* rad > 0: only discs are binned */
#endif
        /* With a correctly rounded sqrt, d2 < rad2 keeps rad - d >= 0; fmax keeps a
         * device's merely faithful sqrt from making a hit negative. */
        const vreal weight = PICK(
            d2 < (vreal)(rad2), fmax((vreal)(rad) - sqrt(d2), (vreal)(R(0))) * inv_rad);
#else
        const vreal weight = PICK(d2 < (vreal)(rad2), (vreal)(R(1)));
#endif
#if defined(OVER)
#ifdef DEPTH_OF_FIELD
        const vreal lit = weight * trans * e[ENTRY_LIGHT];
#else
        const vreal lit = weight * trans;
#endif
        for (int c = 0; c < CHANNELS; ++c)
            light[c] += lit * e[ENTRY_TINT + c];
        trans *= (vreal)(R(1)) - weight * e[ENTRY_ALPHA];
#elif TINT_CHANNELS == 0
        sum[0] += convert_vlong(convert_vint_rte(weight * unit));
#else
        for (int c = 0; c < CHANNELS; ++c)
            sum[c] += convert_vlong(convert_vint_rte(weight * (e[ENTRY_TINT + c] * unit)));
#endif
#endif
    }
    if (r >= h)
        return;
    const size_t at = (size_t)r * (size_t)w;
#ifdef DEPTH_PASS
    /* The depth image: the least camera depth of the discs over each pixel centre,
     * min'ed into depth (+inf where none; kept across the host's chunks, one owner per
     * pixel). A minimum is order-independent: deterministic without fixed point. */
    real nearest_out[PIXEL_VEC];
    STORE_LANES(nearest, nearest_out);
    for (int j = 0; j < PIXEL_VEC; ++j)
        if (c0 + j < w)
            depth[at + (size_t)(c0 + j)] = fmin(depth[at + (size_t)(c0 + j)], nearest_out[j]);
#elif defined(OVER)
    /* One chunk holds every particle (the host's rule for OVER): the image directly,
     * channels interleaved as finish writes them. */
    for (int c = 0; c < CHANNELS; ++c) {
        real out[PIXEL_VEC];
        STORE_LANES(light[c], out);
        for (int j = 0; j < PIXEL_VEC; ++j)
            if (c0 + j < w)
                image[(at + (size_t)(c0 + j)) * CHANNELS + c] = (float)(out[j] * scale);
    }
    /* The premultiplied alpha of the "over" particles: 1 - the light let through. */
    real through[PIXEL_VEC];
    STORE_LANES(trans, through);
    for (int j = 0; j < PIXEL_VEC; ++j)
        if (c0 + j < w)
            coverage[at + (size_t)(c0 + j)] = (float)(R(1) - through[j]);
#else
    const size_t pixels = (size_t)w * (size_t)h;
    for (int c = 0; c < CHANNELS; ++c) {
        long out[PIXEL_VEC];
        STORE_LANES(sum[c], out);
        for (int j = 0; j < PIXEL_VEC; ++j)
            if (c0 + j < w)
                accum[(size_t)c * pixels + at + (size_t)(c0 + j)] += out[j];
    }
#endif
}

/* The fixed-point accumulator (CHANNELS planes of pixels) to float luminance, pixel by
 * pixel with its channels interleaved, scale = exposure (cloudy) or
 * exposure * epsilon / 2^30 (smooth), both set by the host. */
__kernel void finish(__global const long *accum,
                     const real scale,
                     const uint pixels,
                     __global float *image)
{
    const uint gid = get_global_id(0);
    if (gid >= pixels)
        return;
    for (int c = 0; c < CHANNELS; ++c)
        image[(size_t)gid * CHANNELS + c] =
            (float)((real)accum[(size_t)c * pixels + gid] * scale);
}
