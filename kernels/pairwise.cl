/* Forces between every pair of live particles, summed into particle_pair_accel
 * before the integrator runs (it needs every position of the same instant).
 *
 * The laws' numbers are run-time parameters: force_params holds one record per pair
 * kind (particles/forces/nbody.py and boids.py pack them; <KIND>_PARAMS is where it
 * starts), named below; the step's numbers come in step (common.h).
 *
 * HAS_NBODY: the paper's n-body law, each particle pulled by every other one's mass:
 *     a_i = strength * G * sum_j m_j * dir_ij / (d_ij + 1)^2
 * or, with NBODY_PLUMMER, Plummer softening (Newtonian for eps = 0):
 *     a_i = strength * G * sum_j m_j * r_ij / (d_ij^2 + eps^2)^(3/2)
 * Coincident particles (d = 0) contribute nothing instead of a NaN.
 *
 * HAS_BOIDS: Reynolds' flocking rules as accelerations (the original's boids kernel,
 * with its weights as parameters):
 *     cohesion   * (centroid of the others - p_i)
 *   + separation * sum over neighbours closer than the radius of (p_i - p_j)
 *   + alignment  * (mean velocity of the others - v_i)
 * where velocities come from particle_motion: the previous positions, v = (p - p_prev)
 * / dt_prev, for position Verlet (VELOCITY_FROM_PREV), else the velocities themselves.
 *
 * Three ways to lay the same sum out, chosen per device by particles.tuning (same
 * signature, same launch: one work item per slot, any work-group size, slots past
 * count guarded; dead slots contribute nothing; results differ only by rounding):
 *   PAIR_VARIANT 0  one work item per particle, j read straight from global memory
 *                   (the plain version: the reference for the other two).
 *   PAIR_VARIANT 1  CPU: PAIR_VW particles i in the lanes of one vector (PAIR_I such
 *                   vectors per work item), j read once per work item and broadcast,
 *                   so the vector units do PAIR_VW * PAIR_I interactions per j. A
 *                   work-group still covers get_local_size(0) slots: its first
 *                   local_size / (PAIR_VW * PAIR_I) work items do the work and the
 *                   rest return at once (cheap on a CPU device), so the launch is the
 *                   same as every other kernel's.
 *   PAIR_VARIANT 2  GPU: PAIR_I_PER_ITEM particles i per work item (1 by default);
 *                   the work-group stages PAIR_TILE j particles (position and mass) in
 *                   local memory, then every work item sweeps the tile from there, each
 *                   j read once for its PAIR_I_PER_ITEM i's. With more than one i an
 *                   item, a work-group covers PAIR_I_PER_ITEM * local_size slots, so
 *                   only the first 1 / PAIR_I_PER_ITEM of the launch's work-groups have
 *                   slots; the others return whole, at once (see the kernel).
 * Both fast variants evaluate the paper's law with one square root and one division
 *     q = 1 / (d (d + 1)),   a_i += (r_ij q) (q d m_j)   (q = 0 at d = 0)
 * (r q is dir / (d + 1) and q d m is m / (d + 1): each factor stays in range wherever
 * the plain form's dir and m / (d + 1)^2 do) instead of the plain one's two
 * divisions; PAIR_NATIVE (float builds only, set by tuning where it pays) evaluates
 * it as (r native_rsqrt(d^2)) (m native_recip((d + 1)^2)), the d = 0 guard explicit.
 * n-body and boids both work in every variant: boids' centroid and mean velocity sum
 * over all live j (the same sum for every i) and drop i's own term afterwards; i's own
 * separation term is 0.
 */
#include "common.h"

#ifndef PAIR_VARIANT
#define PAIR_VARIANT 0
#endif

#ifdef VELOCITY_FROM_PREV
#define VELOCITY(k, p) (((p) - particle_motion[k]) / dt_prev)
#else
#define VELOCITY(k, p) (particle_motion[k])
#endif

/* The records of force_params (particles/forces/nbody.py, boids.py: params). */
#define NBODY_GS 0         /* the n-body forces' summed strength times G */
#define NBODY_EPS2 1       /* Plummer's eps^2 */
#define BOIDS_COHESION 0   /* weights, times their forces' strengths, summed */
#define BOIDS_SEPARATION 1
#define BOIDS_ALIGNMENT 2
#define BOIDS_RADIUS 3     /* the separation radius */
#define BOIDS_PERCEPTION 4 /* the perception radius (kernels/grid.cl; 0: all particles) */

/* The laws' numbers as the kernels use them, read once per work item into scalars
 * (not a struct: Oclgrind cannot run the intrinsics clang emits for struct arguments). */
#ifdef HAS_NBODY
#define NBODY_LAW                                                               \
    const real nbody_gs = force_params[NBODY_PARAMS + NBODY_GS];               \
    const real nbody_eps2 = force_params[NBODY_PARAMS + NBODY_EPS2];
#else
#define NBODY_LAW const real nbody_gs = R(0), nbody_eps2 = R(0);
#endif
#ifdef HAS_BOIDS
#define BOIDS_LAW                                                               \
    const real boids_cohesion = force_params[BOIDS_PARAMS + BOIDS_COHESION];   \
    const real boids_separation = force_params[BOIDS_PARAMS + BOIDS_SEPARATION]; \
    const real boids_alignment = force_params[BOIDS_PARAMS + BOIDS_ALIGNMENT]; \
    const real boids_radius = force_params[BOIDS_PARAMS + BOIDS_RADIUS];
#else
#define BOIDS_LAW                                                               \
    const real boids_cohesion = R(0), boids_separation = R(0), boids_alignment = R(0), \
               boids_radius = R(0);
#endif

/* Every layout below takes the same arguments, in the order the host passes them. */
#define PAIR_FORCES_ARGS                                                          \
    __global const real4 *particle_pos, __global const real4 *particle_motion,   \
    __global const real *particle_mass, __global const int *particle_death,      \
    __global real4 *particle_pair_accel, __constant const real *force_params,    \
    const uint count, const step_params step

/* The laws' weights, as pair_result takes them. */
#define PAIR_WEIGHTS nbody_gs, boids_cohesion, boids_alignment, boids_separation

/* Opens every layout's kernel: the step's numbers and the laws'. */
#define PAIR_PROLOGUE                                                             \
    const int frame = step.frame;                                                \
    const real dt_prev = step.dt_prev;                                           \
    NBODY_LAW                                                                    \
    BOIDS_LAW

#if PAIR_VARIANT == 0

__kernel void pair_forces(PAIR_FORCES_ARGS)
{
    PAIR_PROLOGUE
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    const real4 pi = particle_pos[gid];
#ifdef HAS_NBODY
    real4 a_grav = (real4)(R(0));
#endif
#ifdef HAS_BOIDS
    const real4 vi = VELOCITY(gid, pi);
    real4 centroid = (real4)(R(0));
    real4 push = (real4)(R(0));
    real4 mean_v = (real4)(R(0));
    int others = 0;
#endif
    for (uint j = 0; j < count; ++j) {
        if (!PARTICLE_ALIVE(particle_death, j, frame))
            continue;
        const real4 pj = particle_pos[j];
        const real4 r = (real4)(pj.x - pi.x, pj.y - pi.y, pj.z - pi.z, R(0));
        const real d = length(r);
#ifdef HAS_NBODY
#ifdef NBODY_PLUMMER
        const real s2 = d * d + nbody_eps2;
        if (s2 > R(0))
            a_grav += r * (particle_mass[j] / (s2 * sqrt(s2)));
#else
        const real d1 = d + R(1);
        a_grav += unit_or_zero(r, d) * (particle_mass[j] / (d1 * d1));
#endif
#endif
#ifdef HAS_BOIDS
        if (j != gid) {
            centroid += pj;
            mean_v += VELOCITY(j, pj);
            others += 1;
            if (d < boids_radius)
                push -= r;
        }
#endif
    }
    real4 a = (real4)(R(0));
#ifdef HAS_NBODY
    a += a_grav * nbody_gs;
#endif
#ifdef HAS_BOIDS
    if (others > 0) {
        const real inv = R(1) / (real)others;
        a += (centroid * inv - pi) * boids_cohesion;
        a += (mean_v * inv - vi) * boids_alignment;
    }
    a += push * boids_separation;
#endif
    a.w = R(0);
    particle_pair_accel[gid] = a;
}

#else /* the fast variants share the per-pair law */

#if defined(PAIR_NATIVE) && defined(PAIR_PTX_FTZ) && !defined(PRECISION_DOUBLE)
/* NVIDIA only (inline PTX), scalar layouts only: the flush-to-zero forms of the two
 * special functions. Without -cl-denorms-are-zero NVIDIA's compiler wraps each
 * rsqrt.approx / div.approx in a subnormal range check (a compare, a select and two
 * multiplications: 27 SASS instructions a pair instead of ~19). Their inputs here are
 * normal floats except d^2 < FLT_MIN (pairs closer than 1.1e-19), which this form
 * counts as coincident (the select below), contributing 0; (d + 1)^2 is in [1, 1e36]. */
#if PAIR_VARIANT == 1
#error "PAIR_PTX_FTZ is scalar: not for the vector lanes of PAIR_VARIANT 1"
#endif
inline float pair_rsqrt_ftz(float x)
{
    float y;
    asm("rsqrt.approx.ftz.f32 %0, %1;" : "=f"(y) : "f"(x));
    return y;
}
inline float pair_rcp_ftz(float x)
{
    float y;
    asm("rcp.approx.ftz.f32 %0, %1;" : "=f"(y) : "f"(x));
    return y;
}
#define PAIR_RSQRT(x) pair_rsqrt_ftz(x)
#define PAIR_RECIP(x) pair_rcp_ftz(x)
#define PAIR_RINV_OK(d2) ((d2) >= FLT_MIN)
#elif defined(PAIR_NATIVE) && !defined(PRECISION_DOUBLE)
#define PAIR_RSQRT(x) native_rsqrt(x)
#define PAIR_RECIP(x) native_recip(x)
#define PAIR_RINV_OK(d2) ((d2) > R(0))
#else
#define PAIR_RSQRT(x) rsqrt(x)
#define PAIR_RECIP(x) (R(1) / (x))
#endif

/* Adds the pair (rx, ry, rz), d2 = |r|^2, of mass m to (ax, ay, az); works on scalars
 * and vectors alike (T: their type; SQRT: the square root to use). Never a NaN: d = 0
 * contributes 0 and an overflowing d2 gives 0 as the exact law's limit (the native
 * form clamps d2 at 1e36, d at 1e18, so that rsqrt(inf) = 0 never meets inf and
 * (d + 1)^2 never overflows: beyond that the pull is below float32's range anyway). */
#ifdef NBODY_PLUMMER
#define NBODY_PAIR(T, SQRT, rx, ry, rz, d2, m, ax, ay, az)                              \
    do {                                                                                \
        const T s2_ = (d2) + nbody_eps2;                                             \
        const T ws_ = (m) / (s2_ * SQRT(s2_));                                          \
        const T w_ = (s2_ > R(0)) ? ws_ : (T)(R(0));                                    \
        ax += (rx) * w_; ay += (ry) * w_; az += (rz) * w_;                              \
    } while (0)
#elif defined(PAIR_NATIVE) && !defined(PRECISION_DOUBLE)
/* rinv and w multiplied once: 14 float operations, a select and 2 special-function
 * ones a pair. In every form the special function (or division) is evaluated before
 * the d = 0 select, never under it: a ternary around the call became a branch per pair
 * on NVIDIA's compiler, which then could not interleave the unrolled pairs. */
#define NBODY_PAIR(T, SQRT, rx, ry, rz, d2, m, ax, ay, az)                              \
    do {                                                                                \
        const T d2c_ = fmin((d2), (T)(R(1e36)));                                        \
        const T rs_ = PAIR_RSQRT(d2c_);                                                 \
        const T rinv_ = PAIR_RINV_OK(d2c_) ? rs_ : (T)(R(0));                           \
        const T d1_ = d2c_ * rinv_ + R(1);                                              \
        const T s_ = rinv_ * ((m) * PAIR_RECIP(d1_ * d1_));                             \
        ax += (rx) * s_; ay += (ry) * s_; az += (rz) * s_;                              \
    } while (0)
#else
#define NBODY_PAIR(T, SQRT, rx, ry, rz, d2, m, ax, ay, az)                              \
    do {                                                                                \
        const T d_ = SQRT(d2);                                                          \
        const T d1_ = d_ + R(1);                                                        \
        const T qs_ = R(1) / (d_ * d1_);                                                \
        const T q_ = ((d2) > R(0)) ? qs_ : (T)(R(0));                                   \
        const T w_ = (q_ > R(0)) ? (q_ * d_) * (m) : (T)(R(0));                         \
        ax += ((rx) * q_) * w_; ay += ((ry) * q_) * w_; az += ((rz) * q_) * w_;         \
    } while (0)
#endif

/* The acceleration of particle i from the sums over all live j (see the top). */
inline real4 pair_result(real nbody_gs, real boids_cohesion, real boids_alignment,
                         real boids_separation, real4 pi, real4 a_grav, real4 sum_p,
                         real4 sum_v, real4 push, real4 vi, int alive_j, int i_alive)
{
    real4 a = (real4)(R(0));
#ifdef HAS_NBODY
    a += a_grav * nbody_gs;
#endif
#ifdef HAS_BOIDS
    const int others = alive_j - i_alive;
    if (i_alive) {
        sum_p -= pi;
        sum_v -= vi;
    }
    if (others > 0) {
        const real inv = R(1) / (real)others;
        a += (sum_p * inv - pi) * boids_cohesion;
        a += (sum_v * inv - vi) * boids_alignment;
    }
    a += push * boids_separation;
#endif
    a.w = R(0);
    return a;
}

#endif

#if PAIR_VARIANT == 1

#ifndef PAIR_VW
#define PAIR_VW 16
#endif
#ifndef PAIR_I
#define PAIR_I 1
#endif
#define PAIR_LANES (PAIR_VW * PAIR_I)
#define PAIR_CAT_(a, b) a##b
#define PAIR_CAT(a, b) PAIR_CAT_(a, b)
#ifdef PRECISION_DOUBLE
typedef PAIR_CAT(double, PAIR_VW) realv;
#else
typedef PAIR_CAT(float, PAIR_VW) realv;
#endif
#define PAIR_UNROLL_ALL _Pragma("unroll")
#define VLOADV PAIR_CAT(vload, PAIR_VW)
#define VSTOREV PAIR_CAT(vstore, PAIR_VW)

/* PARTICLES_SQRT_BUILTIN (a clang-based compiler): the vector square root as one compiler
 * builtin per lane, which the compiler turns back into one vector instruction inline,
 * where PoCL's library sqrt() is an out-of-line call that spills every live vector
 * register around it in the innermost loop. Same IEEE result. */
#ifdef PARTICLES_SQRT_BUILTIN
#ifdef PRECISION_DOUBLE
#define PAIR_S1(x, c) __builtin_sqrt((x).c)
#else
#define PAIR_S1(x, c) __builtin_sqrtf((x).c)
#endif
#if PAIR_VW == 16
#define PAIR_VSQRT(x) ((realv)(PAIR_S1(x, s0), PAIR_S1(x, s1), PAIR_S1(x, s2), PAIR_S1(x, s3),   \
                               PAIR_S1(x, s4), PAIR_S1(x, s5), PAIR_S1(x, s6), PAIR_S1(x, s7),   \
                               PAIR_S1(x, s8), PAIR_S1(x, s9), PAIR_S1(x, sa), PAIR_S1(x, sb),   \
                               PAIR_S1(x, sc), PAIR_S1(x, sd), PAIR_S1(x, se), PAIR_S1(x, sf)))
#elif PAIR_VW == 8
#define PAIR_VSQRT(x) ((realv)(PAIR_S1(x, s0), PAIR_S1(x, s1), PAIR_S1(x, s2), PAIR_S1(x, s3),   \
                               PAIR_S1(x, s4), PAIR_S1(x, s5), PAIR_S1(x, s6), PAIR_S1(x, s7)))
#elif PAIR_VW == 4
#define PAIR_VSQRT(x) ((realv)(PAIR_S1(x, s0), PAIR_S1(x, s1), PAIR_S1(x, s2), PAIR_S1(x, s3)))
#else
#define PAIR_VSQRT(x) sqrt(x)
#endif
#else
#define PAIR_VSQRT(x) sqrt(x)
#endif

__kernel void pair_forces(PAIR_FORCES_ARGS)
{
    PAIR_PROLOGUE
    const uint lid = get_local_id(0);
    const uint group_lo = get_global_id(0) - lid;
    const uint group_hi = min(group_lo + (uint)get_local_size(0), count);
    const uint i0 = group_lo + lid * PAIR_LANES;
    if (i0 >= group_hi)
        return;
    real hx[PAIR_LANES], hy[PAIR_LANES], hz[PAIR_LANES];
    for (int l = 0; l < PAIR_LANES; ++l) {
        const uint i = i0 + l;
        const real4 p = i < group_hi ? particle_pos[i] : (real4)(R(0));
        hx[l] = p.x; hy[l] = p.y; hz[l] = p.z;
    }
    realv xi[PAIR_I], yi[PAIR_I], zi[PAIR_I];
#ifdef HAS_NBODY
    realv ax[PAIR_I], ay[PAIR_I], az[PAIR_I];
#endif
#ifdef HAS_BOIDS
    realv px[PAIR_I], py[PAIR_I], pz[PAIR_I];
    real4 sum_p = (real4)(R(0)), sum_v = (real4)(R(0));
    int alive_j = 0;
#endif
    for (int k = 0; k < PAIR_I; ++k) {
        xi[k] = VLOADV(k, hx); yi[k] = VLOADV(k, hy); zi[k] = VLOADV(k, hz);
#ifdef HAS_NBODY
        ax[k] = ay[k] = az[k] = (realv)(R(0));
#endif
#ifdef HAS_BOIDS
        px[k] = py[k] = pz[k] = (realv)(R(0));
#endif
    }
    for (uint j = 0; j < count; ++j) {
        if (!PARTICLE_ALIVE(particle_death, j, frame))
            continue;
        const real4 pj = particle_pos[j];
#ifdef HAS_NBODY
        const real mj = particle_mass[j];
#endif
#ifdef HAS_BOIDS
        sum_p += pj;
        sum_v += VELOCITY(j, pj);
        alive_j += 1;
#endif
        PAIR_UNROLL_ALL
        for (int k = 0; k < PAIR_I; ++k) {
            const realv rx = pj.x - xi[k], ry = pj.y - yi[k], rz = pj.z - zi[k];
            const realv d2 = rx * rx + ry * ry + rz * rz;
#ifdef HAS_NBODY
            NBODY_PAIR(realv, PAIR_VSQRT, rx, ry, rz, d2, mj, ax[k], ay[k], az[k]);
#endif
#ifdef HAS_BOIDS
            const realv zero = (realv)(R(0));
            const realv rr = (realv)(boids_radius);
            /* d < radius, compared squared (both sides non-negative). */
            px[k] -= (d2 < rr * rr) ? rx : zero;
            py[k] -= (d2 < rr * rr) ? ry : zero;
            pz[k] -= (d2 < rr * rr) ? rz : zero;
#endif
        }
    }
#ifdef HAS_NBODY
    real gx[PAIR_LANES], gy[PAIR_LANES], gz[PAIR_LANES];
    for (int k = 0; k < PAIR_I; ++k) {
        VSTOREV(ax[k], k, gx); VSTOREV(ay[k], k, gy); VSTOREV(az[k], k, gz);
    }
#endif
#ifdef HAS_BOIDS
    real qx[PAIR_LANES], qy[PAIR_LANES], qz[PAIR_LANES];
    for (int k = 0; k < PAIR_I; ++k) {
        VSTOREV(px[k], k, qx); VSTOREV(py[k], k, qy); VSTOREV(pz[k], k, qz);
    }
#endif
    for (int l = 0; l < PAIR_LANES; ++l) {
        const uint i = i0 + l;
        if (i >= group_hi)
            break;
        const real4 pi = (real4)(hx[l], hy[l], hz[l], R(0));
        real4 a_grav = (real4)(R(0)), push = (real4)(R(0)), vi = (real4)(R(0));
        int alive_all = 0, i_alive = 0;
#ifdef HAS_NBODY
        a_grav = (real4)(gx[l], gy[l], gz[l], R(0));
#endif
#ifdef HAS_BOIDS
        push = (real4)(qx[l], qy[l], qz[l], R(0));
        vi = VELOCITY(i, particle_pos[i]);
        alive_all = alive_j;
        i_alive = PARTICLE_ALIVE(particle_death, i, frame) ? 1 : 0;
        particle_pair_accel[i] = pair_result(PAIR_WEIGHTS, pi, a_grav, sum_p, sum_v, push, vi,
                                             alive_all, i_alive);
#else
        particle_pair_accel[i] = pair_result(PAIR_WEIGHTS, pi, a_grav, push, push, push, vi,
                                             alive_all, i_alive);
#endif
    }
}

#elif PAIR_VARIANT == 2

#ifndef PAIR_TILE
#define PAIR_TILE 128
#endif
#ifndef PAIR_UNROLL
#define PAIR_UNROLL 8
#endif
#ifndef PAIR_I_PER_ITEM
#define PAIR_I_PER_ITEM 1
#endif
#define PAIR_STR(x) #x
#define PAIR_UNROLL_BY(n) _Pragma(PAIR_STR(unroll n))
#define PAIR_UNROLL_ALL _Pragma("unroll")
#define PAIR_IPI PAIR_I_PER_ITEM

/* Work-group g covers the PAIR_IPI * ls slots from g * PAIR_IPI * ls; work item lid
 * takes slots lid, lid + ls, ... of them (neighbouring work items read neighbouring
 * slots). The launch is every other kernel's (ceil(count / ls) groups of ls), so only
 * the first ceil(count / (PAIR_IPI * ls)) groups have slots: the rest return before
 * their first barrier, every work item of the group alike. PAIR_IPI = 1 is the plain
 * tiled layout: every group has slots and each item sums its one i in the same order. */
__kernel void pair_forces(PAIR_FORCES_ARGS)
{
    /* x, y, z, mass; dead slots and the slots past count as (0, 0, 0, 0), which
     * adds exactly nothing to the n-body sum (d = 0 there, or m = 0). */
    __local real4 tile[PAIR_TILE];
#ifdef HAS_BOIDS
    __local real4 tile_v[PAIR_TILE]; /* velocity; w: 1 for a live particle, else 0 */
#endif
    PAIR_PROLOGUE
    const uint lid = get_local_id(0);
    const uint ls = get_local_size(0);
    const uint group_lo = (uint)get_group_id(0) * ls * PAIR_IPI; /* uniform in the group */
    if (group_lo >= count)
        return; /* the whole group: no slots left for it */
    real pix[PAIR_IPI], piy[PAIR_IPI], piz[PAIR_IPI];
    real ax[PAIR_IPI], ay[PAIR_IPI], az[PAIR_IPI];
#ifdef HAS_BOIDS
    real4 push[PAIR_IPI];
    real4 sum_p = (real4)(R(0)), sum_v = (real4)(R(0));
    int alive_j = 0;
#endif
    PAIR_UNROLL_ALL
    for (int k = 0; k < PAIR_IPI; ++k) {
        const uint i = group_lo + lid + (uint)k * ls;
        const real4 p = i < count ? particle_pos[i] : (real4)(R(0));
        pix[k] = p.x; piy[k] = p.y; piz[k] = p.z;
        ax[k] = ay[k] = az[k] = R(0);
#ifdef HAS_BOIDS
        push[k] = (real4)(R(0));
#endif
    }
    for (uint base = 0; base < count; base += PAIR_TILE) {
        for (uint t = lid; t < PAIR_TILE; t += ls) {
            const uint j = base + t;
            real4 e = (real4)(R(0));
#ifdef HAS_BOIDS
            real4 v = (real4)(R(0));
#endif
            if (j < count && PARTICLE_ALIVE(particle_death, j, frame)) {
                const real4 pj = particle_pos[j];
#ifdef HAS_NBODY
                e = (real4)(pj.x, pj.y, pj.z, particle_mass[j]);
#else
                e = (real4)(pj.x, pj.y, pj.z, R(0));
#endif
#ifdef HAS_BOIDS
                v = VELOCITY(j, pj);
                v.w = R(1);
#endif
            }
            tile[t] = e;
#ifdef HAS_BOIDS
            tile_v[t] = v;
#endif
        }
        barrier(CLK_LOCAL_MEM_FENCE);
#ifdef HAS_BOIDS
        const real rr = boids_radius * boids_radius;
#endif
        PAIR_UNROLL_BY(PAIR_UNROLL)
        for (uint t = 0; t < PAIR_TILE; ++t) {
            const real4 e = tile[t];
#ifdef HAS_BOIDS
            const real4 v = tile_v[t];
            sum_p += (real4)(e.x, e.y, e.z, R(0));
            sum_v += (real4)(v.x, v.y, v.z, R(0));
            alive_j += v.w > R(0) ? 1 : 0;
#endif
            PAIR_UNROLL_ALL
            for (int k = 0; k < PAIR_IPI; ++k) {
                const real rx = e.x - pix[k], ry = e.y - piy[k], rz = e.z - piz[k];
                const real d2 = rx * rx + ry * ry + rz * rz;
#ifdef HAS_NBODY
                NBODY_PAIR(real, sqrt, rx, ry, rz, d2, e.w, ax[k], ay[k], az[k]);
#endif
#ifdef HAS_BOIDS
                if (v.w > R(0) && d2 < rr)
                    push[k] -= (real4)(rx, ry, rz, R(0));
#endif
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    PAIR_UNROLL_ALL
    for (int k = 0; k < PAIR_IPI; ++k) {
        const uint i = group_lo + lid + (uint)k * ls;
        if (i < count) {
            const real4 pi = (real4)(pix[k], piy[k], piz[k], R(0));
            const real4 a_grav = (real4)(ax[k], ay[k], az[k], R(0));
#ifdef HAS_BOIDS
            const int i_alive = PARTICLE_ALIVE(particle_death, i, frame) ? 1 : 0;
            const real4 pw = particle_pos[i];
            particle_pair_accel[i] = pair_result(PAIR_WEIGHTS, pi, a_grav, sum_p, sum_v,
                                                 push[k], VELOCITY(i, pw), alive_j, i_alive);
#else
            const real4 z = (real4)(R(0));
            particle_pair_accel[i] = pair_result(PAIR_WEIGHTS, pi, a_grav, z, z, z, z, 0, 0);
#endif
        }
    }
}

#endif
