/* The acceleration on one particle from every force the scene contains.
 *
 * Each force kind is compiled in only when the scene uses it (HAS_GRAVITY, HAS_NORMAL,
 * HAS_WIND with their *_COUNT and *_OFFSET into force_params); pairwise forces
 * (n-body, boids) are summed beforehand by pairwise.cl into particle_pair_accel
 * (HAS_PAIR_FORCES). FORCE_NOISE scales each force's strength by (1 + noise * u),
 * u uniform in [-1, 1) from a counter-based hash, only in scenes that ask for noise.
 *
 * Everything here works on LANES particles at once (lanes.h): p holds their positions,
 * idx their slots, and the result their accelerations.
 */
#ifndef PARTICLES_FORCES_H
#define PARTICLES_FORCES_H

#include "lanes.h"

#ifdef HAS_GRAVITY
#include "forces/gravity.cl"
#endif
#ifdef HAS_NORMAL
#include "forces/normal.cl"
#endif
#ifdef HAS_WIND
#include "forces/wind.cl"
#endif

#ifdef FORCE_NOISE
#define NOISE_FACTOR(f, noise_index, k) \
    (R(1) + (f)[noise_index] * lane_signed_unit(seed, idx, step_index, (uint)(k)))
#else
#define NOISE_FACTOR(f, noise_index, k) ((lane)(R(1)))
#endif

inline pvec total_accel(pvec p, __constant const real *force_params,
                        __global const real4 *particle_pair_accel,
                        uint base, lane_uint idx, uint step_index, uint seed)
{
    pvec a = pzero();
#ifdef HAS_GRAVITY
    for (int k = 0; k < GRAVITY_COUNT; ++k) {
        __constant const real *f = force_params + GRAVITY_OFFSET + k * GRAVITY_STRIDE;
        a = padd(a, pscale(gravity_accel(p, f), NOISE_FACTOR(f, 5, GRAVITY_OFFSET + k)));
    }
#endif
#ifdef HAS_NORMAL
    for (int k = 0; k < NORMAL_COUNT; ++k) {
        __constant const real *f = force_params + NORMAL_OFFSET + k * NORMAL_STRIDE;
        a = padd(a, pscale(normal_accel(p, f), NOISE_FACTOR(f, 7, NORMAL_OFFSET + k)));
    }
#endif
#ifdef HAS_WIND
    for (int k = 0; k < WIND_COUNT; ++k) {
        __constant const real *f = force_params + WIND_OFFSET + k * WIND_STRIDE;
        a = padd(a, pscale(wind_accel(p, f), NOISE_FACTOR(f, 7, WIND_OFFSET + k)));
    }
#endif
#ifdef HAS_PAIR_FORCES
    a = padd(a, pload(particle_pair_accel, base));
#endif
    return a;
}

#endif
