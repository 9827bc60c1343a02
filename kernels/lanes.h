/* LANES particles per work item, one per vector lane, for the integrator and check kernels.
 *
 * The particle state is an array of real4 (x, y, z, w) per particle. A kernel that
 * works on one real4 per work item leaves a CPU's vector unit mostly idle: PoCL runs
 * it lane by lane (the step of a memory-bound scene then costs ~5x a copy of its
 * bytes). With LANES = N > 1 (a -D define chosen per device by particles.tuning) each
 * work item loads N consecutive particles, transposes them into one N-wide vector per
 * component (pvec: x, y, z, w), computes every force and update on whole vectors, and
 * transposes back to store. With LANES = 1 (GPUs: one particle per work item is what
 * they vectorise themselves) pvec is real4 and nothing is transposed.
 *
 * The same source serves both: integrator and force code is written once, on pvec and
 * lane values, with the helpers below. Results do not depend on LANES: every lane does
 * the same IEEE operations, in the same order, as LANES = 1 does (tests compare them
 * bit for bit).
 *
 * Ranges: a work item covers slots [base, base + LANES). Buffers always hold a whole
 * number of groups (capacity is a multiple of SLOT_GRANULE, 64 slots, in
 * particles/emitters.py, and LANES divides 64), so a group that straddles count reads
 * in bounds; its lanes at or past count, like dead or fixed particles, are masked: their
 * slots are written back with exactly the values they held (pstore_where).
 */
#ifndef PARTICLES_LANES_H
#define PARTICLES_LANES_H

#include "common.h"

/* Contraction into fused multiply-adds would make results depend on the compiler (and
 * differ between LANES values); this comes before every force and integrator. */
#pragma OPENCL FP_CONTRACT OFF

#ifndef LANES
#define LANES 1
#endif

#define LANE_CAT_(a, b) a##b
#define LANE_CAT(a, b) LANE_CAT_(a, b)

#ifdef PRECISION_DOUBLE
typedef double16 real16;
#else
typedef float16 real16;
#endif

#if LANES == 1
typedef real lane;
typedef int lane_int;
typedef uint lane_uint;
typedef real4 pvec;
#ifdef PRECISION_DOUBLE
typedef long lane_mask;
#else
typedef int lane_mask;
#endif
#define LANE_IOTA 0u
/* Scalar comparisons give 1 or 0; select() on scalars tests != 0. */
#define LANE_MASK(c) ((lane_mask)(c))
#define LANE_REAL(u) ((real)(u))
#else
#if LANES == 4
#define LANE_IOTA ((lane_uint)(0u, 1u, 2u, 3u))
#elif LANES == 8
#define LANE_IOTA ((lane_uint)(0u, 1u, 2u, 3u, 4u, 5u, 6u, 7u))
#elif LANES == 16
#define LANE_IOTA ((lane_uint)(0u, 1u, 2u, 3u, 4u, 5u, 6u, 7u, 8u, 9u, 10u, 11u, 12u, 13u, \
                               14u, 15u))
#else
#error "LANES must be 1, 4, 8 or 16"
#endif
/* Comparisons of floatN give intN masks already; those of doubleN give longN, and int
 * comparisons (slots, death frames) are widened to that. No conversion call is made
 * where none is needed: PoCL 3.0 leaves convert_*, select(), vloadN() and vstoreN()
 * as out-of-line calls, which cost more than the arithmetic of a memory-bound step, so
 * this file uses ?:, pointer casts and swizzles instead. */
#ifdef PRECISION_DOUBLE
typedef LANE_CAT(double, LANES) lane;
typedef LANE_CAT(long, LANES) lane_mask;
#define LANE_MASK(c) LANE_CAT(convert_long, LANES)(c)
#define LANE_REAL(u) LANE_CAT(convert_double, LANES)(u)
#else
typedef LANE_CAT(float, LANES) lane;
typedef LANE_CAT(int, LANES) lane_mask;
#define LANE_MASK(c) (c)
#define LANE_REAL(u) LANE_CAT(convert_float, LANES)(u)
#endif
typedef LANE_CAT(int, LANES) lane_int;
typedef LANE_CAT(uint, LANES) lane_uint;
/* Vector comparisons give -1 (all bits) or 0 per lane, and ?: tests the top bit. */
typedef struct {
    lane x, y, z, w;
} pvec;
#endif

/* The square root of a lane value. With PARTICLES_SQRT_BUILTIN (set by particles.tuning
 * for PoCL's CPU device, whose library calls sqrt() out of line, also for vectors) each
 * lane's root is the compiler's inline instruction, which it vectorises again; it is
 * the same correctly rounded IEEE sqrt. Elsewhere the OpenCL sqrt(). */
#ifdef PARTICLES_SQRT_BUILTIN
#ifdef PRECISION_DOUBLE
#define LANE_SQRT1(x) __builtin_sqrt(x)
#else
#define LANE_SQRT1(x) __builtin_sqrtf(x)
#endif
#if LANES == 1
#define LANE_SQRT(x) LANE_SQRT1(x)
#else
inline lane LANE_SQRT(lane v)
{
#define LANE_SQRT4(v) LANE_SQRT1((v).s0), LANE_SQRT1((v).s1), LANE_SQRT1((v).s2), LANE_SQRT1((v).s3)
#if LANES == 4
    return (lane)(LANE_SQRT4(v));
#elif LANES == 8
    return (lane)(LANE_SQRT4(v.lo), LANE_SQRT4(v.hi));
#else
    return (lane)(LANE_SQRT4(v.lo.lo), LANE_SQRT4(v.lo.hi), LANE_SQRT4(v.hi.lo),
                  LANE_SQRT4(v.hi.hi));
#endif
#undef LANE_SQRT4
}
#endif
#else
#define LANE_SQRT(x) sqrt(x)
#endif

/* Conversions lane by lane, inline: for LANES > 1 clang's __builtin_convertvector (the
 * lane-wise fptosi / sitofp / uitofp casts; PoCL 3.0 calls convert_* out of line), for
 * LANES = 1 plain casts (GPUs, whatever their compiler). LANE_AS_UINT reinterprets. */
#if LANES == 1
#define LANE_TO_INT(v) ((int)(v))
#define LANE_INT_TO_REAL(v) ((real)(v))
#define LANE_UINT_TO_REAL(v) ((real)(v))
#define LANE_AS_UINT(v) ((uint)(v))
#else
#define LANE_TO_INT(v) __builtin_convertvector((v), lane_int)
#define LANE_INT_TO_REAL(v) __builtin_convertvector((v), lane)
#define LANE_UINT_TO_REAL(v) __builtin_convertvector((v), lane)
#define LANE_AS_UINT(v) LANE_CAT(as_uint, LANES)(v)
#endif

/* floor(x) as an int, lane by lane (x within +-2^31; callers clamp): the truncation,
 * less one where it rounded up (a negative x with a fraction). */
#if LANES == 1
#define LANE_FLOOR_INT(x) ((int)floor(x))
#else
#define LANE_FLOOR_INT(x) (LANE_TO_INT(x) + __builtin_convertvector(             \
                               LANE_INT_TO_REAL(LANE_TO_INT(x)) > (x), lane_int))
#endif

/* Whether x is finite, lane by lane, without isfinite() (an out-of-line call on PoCL):
 * x - x is 0 exactly for finite x; inf - inf and NaN give NaN, which fails ==. */
#define LANE_FINITE(x) ((x) - (x) == R(0))

/* b where m holds, else a, lane by lane (m: a lane_mask). */
#define LANE_SELECT(a, b, m) ((m) ? (b) : (a))

/* -- pvec arithmetic: for LANES = 1 exactly the real4 operators --------------------- */

#if LANES == 1
inline pvec pvec_of(lane x, lane y, lane z, lane w) { return (real4)(x, y, z, w); }
inline pvec padd(pvec a, pvec b) { return a + b; }
inline pvec psub(pvec a, pvec b) { return a - b; }
inline pvec pscale(pvec a, lane s) { return a * s; }
inline pvec pselect(pvec a, pvec b, lane_mask m) { return m ? b : a; }
#else
inline pvec pvec_of(lane x, lane y, lane z, lane w)
{
    pvec p;
    p.x = x; p.y = y; p.z = z; p.w = w;
    return p;
}
inline pvec padd(pvec a, pvec b) { return pvec_of(a.x + b.x, a.y + b.y, a.z + b.z, a.w + b.w); }
inline pvec psub(pvec a, pvec b) { return pvec_of(a.x - b.x, a.y - b.y, a.z - b.z, a.w - b.w); }
inline pvec pscale(pvec a, lane s) { return pvec_of(a.x * s, a.y * s, a.z * s, a.w * s); }
inline pvec pselect(pvec a, pvec b, lane_mask m)
{
    return pvec_of(m ? b.x : a.x, m ? b.y : a.y, m ? b.z : a.z, m ? b.w : a.w);
}
#endif

inline pvec pzero(void) { return pvec_of(R(0), R(0), R(0), R(0)); }

/* a + delta with w (unused, 0) kept as it was. */
inline pvec pmoved(pvec a, pvec delta)
{
    pvec q = padd(a, delta);
    q.w = a.w;
    return q;
}

/* -- loads and stores: real4 array <-> pvec, transposed by swizzles ----------------- */

#if LANES == 1
inline pvec pload(__global const real4 *a, uint base) { return a[base]; }
inline void pstore(__global real4 *a, uint base, pvec p) { a[base] = p; }
#else
/* Four particles (x0 y0 z0 w0 x1 ...) are one real16; base is a multiple of LANES, so
 * the casts are aligned. Lane group k of a vector: */
#if LANES == 4
#define LANE_QUAD(v, k) (v)
#elif LANES == 8
#define LANE_QUAD(v, k) ((k) == 0 ? (v).lo : (v).hi)
#else
#define LANE_QUAD(v, k) \
    ((k) == 0 ? (v).lo.lo : (k) == 1 ? (v).lo.hi : (k) == 2 ? (v).hi.lo : (v).hi.hi)
#endif
#define LANE_CHUNK(a, base, k) (((__global const real16 *)((a) + (base)))[k])

inline pvec pload(__global const real4 *a, uint base)
{
    const real16 c0 = LANE_CHUNK(a, base, 0);
#if LANES == 4
    return pvec_of(c0.s048c, c0.s159d, c0.s26ae, c0.s37bf);
#elif LANES == 8
    const real16 c1 = LANE_CHUNK(a, base, 1);
    return pvec_of((lane)(c0.s048c, c1.s048c), (lane)(c0.s159d, c1.s159d),
                   (lane)(c0.s26ae, c1.s26ae), (lane)(c0.s37bf, c1.s37bf));
#else
    const real16 c1 = LANE_CHUNK(a, base, 1), c2 = LANE_CHUNK(a, base, 2),
                 c3 = LANE_CHUNK(a, base, 3);
    return pvec_of((lane)(c0.s048c, c1.s048c, c2.s048c, c3.s048c),
                   (lane)(c0.s159d, c1.s159d, c2.s159d, c3.s159d),
                   (lane)(c0.s26ae, c1.s26ae, c2.s26ae, c3.s26ae),
                   (lane)(c0.s37bf, c1.s37bf, c2.s37bf, c3.s37bf));
#endif
}

inline void pstore(__global real4 *a, uint base, pvec p)
{
#ifdef LANES_UNALIGNED_STORE
    /* a + base need not be aligned to four records (project.cl's motion-blur samples
     * start at any record of one screen buffer): one real4 store a record, each aligned
     * as every record is. Shuffles and plain stores, no built-in call (vstore16 is a
     * call into the kernel library, which a library of the wrong vector ABI breaks). */
#pragma unroll
    for (int k = 0; k < LANES / 4; ++k) {
        const real16 q = ((real16)(LANE_QUAD(p.x, k), LANE_QUAD(p.y, k), LANE_QUAD(p.z, k),
                                   LANE_QUAD(p.w, k))).s048c159d26ae37bf;
        a[base + 4 * k] = q.s0123;
        a[base + 4 * k + 1] = q.s4567;
        a[base + 4 * k + 2] = q.s89ab;
        a[base + 4 * k + 3] = q.scdef;
    }
#else
    __global real16 *chunk = (__global real16 *)(a + base);
#pragma unroll
    for (int k = 0; k < LANES / 4; ++k)
        chunk[k] = ((real16)(LANE_QUAD(p.x, k), LANE_QUAD(p.y, k), LANE_QUAD(p.z, k),
                             LANE_QUAD(p.w, k))).s048c159d26ae37bf;
#endif
}
#endif

/* Store p where m holds; elsewhere the slot keeps old, the value it held (LANES = 1
 * skips the store instead). */
inline void pstore_where(__global real4 *a, uint base, lane_mask m, pvec p, pvec old)
{
#if LANES == 1
    if (m)
        a[base] = p;
#else
    pstore(a, base, pselect(old, p, m));
#endif
}

/* -- per-lane particle data (uchar flags widened to int lanes) ------------------------ */

#if LANES == 1
#define LANE_LOAD_INT(ptr, base) ((ptr)[base])
#define LANE_LOAD_UCHAR(ptr, base) ((int)(ptr)[base])
#else
#define LANE_LOAD_INT(ptr, base) (*(__global const lane_int *)((ptr) + (base)))
#define LANE_LOAD_UCHAR(ptr, base) \
    LANE_CAT(convert_int, LANES)(*(__global const LANE_CAT(uchar, LANES) *)((ptr) + (base)))
#endif

/* Whether any lane of m is set: an OR tree of swizzles (any() is an out-of-line call
 * on PoCL 3.0, dearer than a whole group of a memory-bound kernel). */
inline int lanes_any(lane_mask m)
{
#if LANES == 1
    return m != 0;
#else
#ifdef PRECISION_DOUBLE
#define LANE_MASK_T(n) LANE_CAT(long, n)
#else
#define LANE_MASK_T(n) LANE_CAT(int, n)
#endif
#if LANES == 16
    const LANE_MASK_T(8) m8 = m.lo | m.hi;
#elif LANES == 8
    const LANE_MASK_T(8) m8 = m;
#endif
#if LANES >= 8
    const LANE_MASK_T(4) m4 = m8.lo | m8.hi;
#else
    const LANE_MASK_T(4) m4 = m;
#endif
    const LANE_MASK_T(2) m2 = m4.lo | m4.hi;
#undef LANE_MASK_T
    return (m2.lo | m2.hi) != 0;
#endif
}

/* The lanes where m does not hold (scalar masks are 1 or 0, vector ones -1 or 0). */
#if LANES == 1
#define lane_not(m) ((lane_mask)(!(m)))
#else
#define lane_not(m) (~(m))
#endif

/* Each lane of m as an int, 0 or not, into out[LANES] (for the rare per-lane work). */
inline void lanes_to_ints(lane_mask m, int *out)
{
#if LANES == 1
    out[0] = m != 0;
#else
    const lane_int as_int = __builtin_convertvector(m, lane_int);
    LANE_CAT(vstore, LANES)(as_int, 0, out);
#endif
}

/* Lanes below the count holding a live particle. */
inline lane_mask lanes_alive(lane_uint idx, uint count, uint base,
                             __global const int *particle_death, int frame)
{
#ifdef HAS_LIFETIME
    const lane_int death = LANE_LOAD_INT(particle_death, base);
    return LANE_MASK((idx < count) & ((death < 0) | (frame < death)));
#else
    return LANE_MASK(idx < count);
#endif
}

/* The counter-based hash of common.h, lane by lane: the same bits as hash_u32. */
inline lane_uint lane_hash_u32(lane_uint x)
{
    x ^= x >> 16; x *= 0x7feb352dU;
    x ^= x >> 15; x *= 0x846ca68bU;
    x ^= x >> 16;
    return x;
}

/* hash_signed_unit(seed, particle, step, k) of common.h for each lane's particle. */
inline lane lane_signed_unit(uint seed, lane_uint particle, uint step, uint k)
{
    const uint per_step = hash_u32(step ^ hash_u32(k));
    const lane_uint h = lane_hash_u32(seed ^ lane_hash_u32(particle ^ per_step));
    return LANE_REAL(h >> 8) * R(1.0 / 8388608.0) - R(1);
}

#endif
