/* The acceleration on one particle from every force the scene contains.
 *
 * Point forces (particles/forces/<kind>.py with kernels/forces/<kind>.cl): each kind
 * the scene uses fills one slot i < POINT_FORCE_KINDS, in the order the kinds first
 * appear in the scene, with the host's defines
 *     PF_KIND_i    the kind's name: its file forces/<name>.cl defines <name>_accel
 *     PF_COUNT_i   how many forces of that kind
 *     PF_OFFSET_i  where the first one's record starts in force_params
 *     PF_STRIDE_i  reals per record
 * and one loop, PF_ACCUMULATE, sums the forces of each slot. Nothing here names a kind:
 * a new kind is its module and its .cl file.
 *
 * A record starts with the fields every point force has (F_X ... F_NOISE, in the order
 * of particles/params.py POINT_HEADER); the kind's own numbers follow from F_PARAMS, each
 * named in its .cl file. <kind>_accel(p, v, f, time, seed) gets the positions p and
 * velocities v of this work item's particles (v: the integrator's estimate, zero unless
 * a kind of the scene needs it, FORCES_NEED_VELOCITY), its record f, the simulated time
 * at the start of the step and the scene's random-stream key (for fields that evolve or
 * are seeded), and returns the acceleration with the force's strength applied; noise
 * (FORCE_NOISE) scales it by (1 + noise * u), u uniform in [-1, 1) from a counter-based
 * hash, per particle, step and force.
 *
 * Pairwise forces (n-body, boids) are summed beforehand by pairwise.cl into
 * particle_pair_accel (HAS_PAIR_FORCES).
 *
 * Everything here works on LANES particles at once (lanes.h): p holds their positions,
 * idx their slots, and the result their accelerations.
 */
#ifndef PARTICLES_FORCES_H
#define PARTICLES_FORCES_H

#include "lanes.h"

/* The header of every point force's record (particles/params.py POINT_HEADER). */
#define F_X 0
#define F_Y 1
#define F_Z 2
#define F_STRENGTH 3
#define F_NOISE 4
#define F_AX 5             /* the unit axis */
#define F_AY 6
#define F_AZ 7
#define F_FALLOFF 8        /* falloff.strength */
#define F_FALLOFF_MIN 9
#define F_FALLOFF_MAX 10
#define F_FALLOFF_SHAPE 11 /* 0 sphere, 1 tube, 2 plane */
#ifdef GROUPS
/* A scene with emitter groups (particles/scene/model.py System.group_mask): each record
 * carries the 32-bit mask of the particles it acts on as two exact 16-bit halves (a
 * float32 real holds integers to 2^24 only), bit 0 the initial particles and bit k + 1
 * emitter k's; particle_group holds each particle's bit number. */
#define F_GROUP_LO 12
#define F_GROUP_HI 13
#define F_PARAMS 14
#else
/* The kind's own numbers start here. */
#define F_PARAMS 12
#endif

/* -- the falloff every point force shares -------------------------------------------
 *
 *     F = 1 / (d + 1)^falloff.strength   where falloff.min <= d <= falloff.max, else 0
 *
 * d by falloff.shape: |r| (sphere: the distance to the force's point), |r - (r.a)a|
 * (tube: to its axis), |r.a| (plane: to the plane through the point normal to the
 * axis); r = p - c. Structure comes from the host, per kind: <KIND>_FALLOFF_POW, the
 * exponent when all the kind's forces share a small integer one (multiplications), else
 * -1 (powr at run time); <KIND>_FALLOFF_SHAPES, the shapes its forces use (bit 0 sphere,
 * 1 tube, 2 plane), so that a scene of spheres compiles no other. A kind calls
 *     FALLOFF_DISTANCE(KIND, rx, ry, rz, len, f)   d (len: |r|, which it has already)
 *     FALLOFF_OVER(KIND, d, den, f)                 F / den, 0 outside the range or
 *                                                   where den is 0
 * so that a law with its own division (dir = r / |r|) shares it with the falloff's:
 * one division per force and particle. */
inline lane falloff_distance(lane rx, lane ry, lane rz, lane len, __constant const real *f,
                             const int shapes)
{
    if (shapes == 1)
        return len;
    const lane along = rx * f[F_AX] + ry * f[F_AY] + rz * f[F_AZ];
    const real shape = f[F_FALLOFF_SHAPE];
    lane d = len;
    if ((shapes & 2) && shape == R(1)) {
        const lane qx = rx - along * f[F_AX], qy = ry - along * f[F_AY],
                   qz = rz - along * f[F_AZ];
        d = LANE_SQRT(qx * qx + qy * qy + qz * qz);
    }
    if ((shapes & 4) && shape == R(2))
        d = LANE_SELECT(along, -along, along < R(0));
    return d;
}

inline lane falloff_over(lane d, lane den, __constant const real *f, const int pow)
{
    lane fall = (lane)(R(1));
    if (pow >= 0) {
#pragma unroll
        for (int k = 0; k < 8; ++k)
            if (k < pow)
                fall *= d + R(1);
    } else {
        fall = powr(d + R(1), (lane)(f[F_FALLOFF]));
    }
    const lane_mask inside =
        LANE_MASK((d >= f[F_FALLOFF_MIN]) & (d <= f[F_FALLOFF_MAX]) & (den > R(0)));
    return LANE_SELECT((lane)(R(0)), R(1) / LANE_SELECT((lane)(R(1)), den * fall, inside),
                       inside);
}

/* A kind whose forces all have spheres and exponent 0 (the default falloff) has F = 1
 * within [min, max] and 0 outside: the range is compared on squared distances, so that a
 * law that needs no |r| of its own (harmonic, drag, the vortex's test) pays no square
 * root for it. FALLOFF_PLAIN(KIND) says so at compile time. */
#define FALLOFF_PLAIN(KIND) (KIND##_FALLOFF_SHAPES == 1 && KIND##_FALLOFF_POW == 0)
inline lane falloff_range2(lane len2, __constant const real *f)
{
    const real lo = f[F_FALLOFF_MIN], hi = f[F_FALLOFF_MAX];
    return LANE_SELECT((lane)(R(0)), (lane)(R(1)),
                       LANE_MASK((len2 >= lo * lo) & (len2 <= hi * hi)));
}

#define FALLOFF_DISTANCE(KIND, rx, ry, rz, len, f) \
    falloff_distance((rx), (ry), (rz), (len), (f), KIND##_FALLOFF_SHAPES)
#define FALLOFF_OVER(KIND, d, den, f) falloff_over((d), (den), (f), KIND##_FALLOFF_POW)

/* F itself, for a law with no division of its own to share (harmonic, drag, turbulence):
 * from |r|^2, with a square root only where the kind's falloff needs d. */
inline lane falloff_factor(lane rx, lane ry, lane rz, lane len2, __constant const real *f,
                           const int shapes, const int pow)
{
    if (shapes == 1 && pow == 0)
        return falloff_range2(len2, f);
    const lane len = LANE_SQRT(len2);
    return falloff_over(falloff_distance(rx, ry, rz, len, f, shapes), (lane)(R(1)), f, pow);
}
#define FALLOFF_FACTOR(KIND, rx, ry, rz, len2, f) \
    falloff_factor((rx), (ry), (rz), (len2), (f), KIND##_FALLOFF_SHAPES, KIND##_FALLOFF_POW)

#ifndef POINT_FORCE_KINDS
#define POINT_FORCE_KINDS 0
#endif

#define PF_STR_(x) #x
#define PF_STR(x) PF_STR_(x)
#define PF_FILE(kind) PF_STR(forces/kind.cl)
#define PF_CAT_(a, b) a##b
#define PF_CAT(a, b) PF_CAT_(a, b)

#if POINT_FORCE_KINDS > 0
#include PF_FILE(PF_KIND_0)
#endif
#if POINT_FORCE_KINDS > 1
#include PF_FILE(PF_KIND_1)
#endif
#if POINT_FORCE_KINDS > 2
#include PF_FILE(PF_KIND_2)
#endif
#if POINT_FORCE_KINDS > 3
#include PF_FILE(PF_KIND_3)
#endif
#if POINT_FORCE_KINDS > 4
#include PF_FILE(PF_KIND_4)
#endif
#if POINT_FORCE_KINDS > 5
#include PF_FILE(PF_KIND_5)
#endif
#if POINT_FORCE_KINDS > 6
#include PF_FILE(PF_KIND_6)
#endif
#if POINT_FORCE_KINDS > 7
#include PF_FILE(PF_KIND_7)
#endif
#if POINT_FORCE_KINDS > 8
#include PF_FILE(PF_KIND_8)
#endif
#if POINT_FORCE_KINDS > 9
#include PF_FILE(PF_KIND_9)
#endif
#if POINT_FORCE_KINDS > 10
#include PF_FILE(PF_KIND_10)
#endif
#if POINT_FORCE_KINDS > 11
#include PF_FILE(PF_KIND_11)
#endif
#if POINT_FORCE_KINDS > 12
#include PF_FILE(PF_KIND_12)
#endif
#if POINT_FORCE_KINDS > 13
#include PF_FILE(PF_KIND_13)
#endif
#if POINT_FORCE_KINDS > 14
#include PF_FILE(PF_KIND_14)
#endif
#if POINT_FORCE_KINDS > 15
#include PF_FILE(PF_KIND_15)
#endif

/* The force's stream is its record's offset as it would be without emitter groups:
 * unique in the scene, and a force's noise stays the same when a group is added to the
 * scene (PF_RECORDS_i: the point force records before slot i, each 2 group fields
 * longer). */
#ifdef GROUPS
#define NOISE_STREAM(f, i, k) \
    ((uint)((f) - force_params) - 2u * (uint)(PF_RECORDS_##i + (k)))
#else
#define NOISE_STREAM(f, i, k) ((uint)((f) - force_params))
#endif
#ifdef FORCE_NOISE
#define NOISE_FACTOR(f, stream) \
    (R(1) + (f)[F_NOISE] * lane_signed_unit(seed, idx, step_index, (stream)))
#else
#define NOISE_FACTOR(f, stream) ((lane)(R(1)))
#endif

#ifdef GROUPS
/* Whether each lane's particle (its bit number in group) is in a mask's set. */
inline lane_mask group_has(uint mask, lane_int group)
{
    return LANE_MASK(((((lane_int)((int)mask)) >> group) & 1) != 0);
}
/* The lanes whose particles the force of record f acts on. */
inline lane_mask in_group(__constant const real *f, lane_int group)
{
    return group_has((uint)f[F_GROUP_LO] | ((uint)f[F_GROUP_HI] << 16), group);
}
/* A force's acceleration kept where it acts, exactly zero elsewhere (a select, not a
 * product: an infinite acceleration outside the group stays out). */
#define GROUP_KEEP(f, a) pselect(pzero(), (a), in_group((f), group))
#define GROUP_PARAM , lane_int group
#define GROUP_PASS , group
#else
#define GROUP_KEEP(f, a) (a)
#define GROUP_PARAM
#define GROUP_PASS
#endif

/* The forces of slot i, one record after the other. */
#define PF_ACCUMULATE(i)                                                                   \
    for (int k = 0; k < PF_COUNT_##i; ++k) {                                              \
        __constant const real *f = force_params + PF_OFFSET_##i + k * PF_STRIDE_##i;      \
        a = padd(a, GROUP_KEEP(f, pscale(PF_CAT(PF_KIND_##i, _accel)(p, v, f, time, seed), \
                                         NOISE_FACTOR(f, NOISE_STREAM(f, i, k))))); \
    }

/* group (GROUPS only): each lane's particle's bit number in the forces' masks. */
inline pvec total_accel(pvec p, pvec v, __constant const real *force_params,
                        __global const real4 *particle_pair_accel,
                        uint base, lane_uint idx, uint step_index, uint seed, real time
                        GROUP_PARAM)
{
    pvec a = pzero();
#if POINT_FORCE_KINDS > 0
    PF_ACCUMULATE(0)
#endif
#if POINT_FORCE_KINDS > 1
    PF_ACCUMULATE(1)
#endif
#if POINT_FORCE_KINDS > 2
    PF_ACCUMULATE(2)
#endif
#if POINT_FORCE_KINDS > 3
    PF_ACCUMULATE(3)
#endif
#if POINT_FORCE_KINDS > 4
    PF_ACCUMULATE(4)
#endif
#if POINT_FORCE_KINDS > 5
    PF_ACCUMULATE(5)
#endif
#if POINT_FORCE_KINDS > 6
    PF_ACCUMULATE(6)
#endif
#if POINT_FORCE_KINDS > 7
    PF_ACCUMULATE(7)
#endif
#if POINT_FORCE_KINDS > 8
    PF_ACCUMULATE(8)
#endif
#if POINT_FORCE_KINDS > 9
    PF_ACCUMULATE(9)
#endif
#if POINT_FORCE_KINDS > 10
    PF_ACCUMULATE(10)
#endif
#if POINT_FORCE_KINDS > 11
    PF_ACCUMULATE(11)
#endif
#if POINT_FORCE_KINDS > 12
    PF_ACCUMULATE(12)
#endif
#if POINT_FORCE_KINDS > 13
    PF_ACCUMULATE(13)
#endif
#if POINT_FORCE_KINDS > 14
    PF_ACCUMULATE(14)
#endif
#if POINT_FORCE_KINDS > 15
    PF_ACCUMULATE(15)
#endif
#ifdef HAS_PAIR_FORCES
    a = padd(a, pload(particle_pair_accel, base));
#endif
    return a;
}

#endif
