/* Lights for the particles composited "over" (particles/render/lights.py has the model
 * and its NumPy reference): for one directional light, each "over" particle's
 * transmittance towards the light, T_i = exp(-tau_i), the optical depth tau_i summed
 * over the "over" particles j nearer the light whose disc, seen along the light, covers
 * particle i:
 *
 *     tau_i = sum_j -ln(1 - min(alpha_j * p_j(r_ij), 1 - 2^-20))
 *
 * r_ij the distance between them across the light's rays, p_j the render mode's disc
 * profile at that distance (cloudy 1, smooth 1 - r / size_j, 0 past size_j) and alpha_j
 * the particle's opacity times its fade (look.h), "nearer" the order of (depth along
 * the light, slot): exactly the transmittance prod(1 - alpha_j p_j) that compositing
 * the light through them would give (the approach of Krakatoa's attenuation maps, with
 * every particle a disc instead of a map cell). Then particle_light[i] += colour *
 * intensity * T_i; the host fills it with the ambient light first.
 *
 * Not all pairs: the particles are binned on the light's plane into square cells of
 * edge cell (at least every disc's diameter, so a disc touches at most 2 x 2 cells)
 * hashed into `buckets` lists (count, host scan, fill, as render.cl's tiles), and a
 * particle sums over the entries of its own cell only. An entry holds its cell, so a
 * hash collision costs a test, never a wrong sum. tau is summed in 64-bit fixed point
 * (2^-40), so the result is the same whatever order the fill's atomics left.
 *
 * basis: the light's frame, e1 (s0-s2), e2 (s4-s6) across the rays and d (s8-sa) along
 * them (unit vectors; depth = p . d grows away from the light).
 */
#include "common.h"
#include "look.h"

#pragma OPENCL FP_CONTRACT OFF

#ifdef PRECISION_DOUBLE
typedef double16 basis_t;
typedef ulong key_t;
#define AS_KEY(x) as_ulong(x)
#define KEY_AS_REAL(k) as_double(k)
#else
typedef float16 basis_t;
typedef uint key_t;
#define AS_KEY(x) as_uint(x)
#define KEY_AS_REAL(k) as_float(k)
#endif

/* An entry: a, b (across the rays), depth, size, alpha, slot, cell a, cell b. */
#define LIGHT_ENTRY 8
#define TAU_ONE 1099511627776.0 /* 2^40 */
#define ALPHA_MAX (R(1) - R(9.5367431640625e-07))

inline uint cell_hash(int ca, int cb, uint mask)
{
    uint h = (uint)ca * 0x9E3779B1u ^ ((uint)cb + 0x7F4A7C15u) * 0x85EBCA77u;
    h ^= h >> 15;
    h *= 0xC2B2AE3Du;
    h ^= h >> 13;
    return h & mask;
}

/* A position in the light's frame: (a, b) across its rays, z the depth along them. */
inline real4 light_coords(real4 p, basis_t basis)
{
    return (real4)(p.x * basis.s0 + p.y * basis.s1 + p.z * basis.s2,
                   p.x * basis.s4 + p.y * basis.s5 + p.z * basis.s6,
                   p.x * basis.s8 + p.y * basis.s9 + p.z * basis.sa, R(0));
}

/* Whether slot i is an "over" particle alive and finite, with its look. */
inline int lit_particle(__global const real4 *particle_pos, __global const int *particle_death,
                        __global const real4 *particle_color,
                        __global const real *particle_birth, __global const real *look,
                        uint i, int frame, real now, real4 *p, particle_look_t *pl)
{
    if (!PARTICLE_ALIVE(particle_death, i, frame))
        return 0;
    *p = particle_pos[i];
    if (!(isfinite(p->x) && isfinite(p->y) && isfinite(p->z)))
        return 0;
    *pl = particle_look(look, particle_color[i], PARTICLE_DEATH(i), particle_birth[i], now);
    return pl->over;
}

__kernel void light_bin(__global const real4 *particle_pos,
                        __global const int *particle_death,
                        __global const real4 *particle_color,
                        __global const real *particle_birth,
                        __global const real *look,
                        const uint count,
                        const int frame,
                        const real now,
                        const basis_t basis,
                        const real inv_cell,
                        const uint mask,
                        const int fill,
                        __global uint *counts,
                        __global uint *cursor,
                        __global const uint *offsets,
                        __global real *entries)
{
    const uint i = get_global_id(0);
    if (i >= count)
        return;
    real4 p;
    particle_look_t pl;
    if (!lit_particle(particle_pos, particle_death, particle_color, particle_birth, look, i,
                      frame, now, &p, &pl))
        return;
    const real alpha = pl.opacity * pl.fade;
    if (!(alpha > R(0)))
        return;
    const real4 q = light_coords(p, basis);
    const real a = q.x, b = q.y, z = q.z;
    const real s = pl.size;
    const int a0 = (int)floor((a - s) * inv_cell), a1 = (int)floor((a + s) * inv_cell);
    const int b0 = (int)floor((b - s) * inv_cell), b1 = (int)floor((b + s) * inv_cell);
    for (int cb = b0; cb <= b1; ++cb)
        for (int ca = a0; ca <= a1; ++ca) {
            const uint bucket = cell_hash(ca, cb, mask);
            if (!fill) {
                atomic_inc(&counts[bucket]);
                continue;
            }
            const uint slot = atomic_inc(&cursor[bucket]);
            if (slot >= counts[bucket])
                continue;
            __global real *e = entries + LIGHT_ENTRY * ((size_t)offsets[bucket] + slot);
            e[0] = a;
            e[1] = b;
            e[2] = z;
            e[3] = s;
            e[4] = alpha;
            e[5] = KEY_AS_REAL((key_t)i);
            e[6] = KEY_AS_REAL((key_t)(uint)ca);
            e[7] = KEY_AS_REAL((key_t)(uint)cb);
        }
}

__kernel void light_gather(__global const real4 *particle_pos,
                           __global const int *particle_death,
                           __global const real4 *particle_color,
                           __global const real *particle_birth,
                           __global const real *look,
                           const uint count,
                           const int frame,
                           const real now,
                           const basis_t basis,
                           const real inv_cell,
                           const uint mask,
                           __global const uint *counts,
                           __global const uint *cursor,
                           __global const uint *offsets,
                           __global const real *entries,
                           const real4 light,
                           __global real4 *particle_light)
{
    const uint i = get_global_id(0);
    if (i >= count)
        return;
    real4 p;
    particle_look_t pl;
    if (!lit_particle(particle_pos, particle_death, particle_color, particle_birth, look, i,
                      frame, now, &p, &pl))
        return;
    const real4 q = light_coords(p, basis);
    const real a = q.x, b = q.y, z = q.z;
    const int ca = (int)floor(a * inv_cell), cb = (int)floor(b * inv_cell);
    const uint bucket = cell_hash(ca, cb, mask);
    const uint n = min(counts[bucket], cursor[bucket]);
    __global const real *list = entries + LIGHT_ENTRY * (size_t)offsets[bucket];
    long tau = 0;
    for (uint k = 0; k < n; ++k) {
        __global const real *e = list + LIGHT_ENTRY * (size_t)k;
        if ((int)(uint)AS_KEY(e[6]) != ca || (int)(uint)AS_KEY(e[7]) != cb)
            continue;  /* another cell of the same bucket */
        const uint j = (uint)AS_KEY(e[5]);
        if (!(e[2] < z || (e[2] == z && j < i)))
            continue;  /* not nearer the light (itself included) */
        const real da = e[0] - a, db = e[1] - b;
        const real r2 = da * da + db * db;
        const real s = e[3];
        if (!(r2 < s * s))
            continue;
#ifdef RENDER_SMOOTH
        const real profile = fmax(R(1) - sqrt(r2) / s, R(0));
#else
        const real profile = R(1);
#endif
        const real cover = fmin(e[4] * profile, ALPHA_MAX);
        tau += convert_long_rte(-log(R(1) - cover) * R(TAU_ONE));
    }
    const real t = exp(-(real)tau * R(1.0 / TAU_ONE));
    particle_light[i] += light * t;
}
