/* Shared definitions for every kernel file.
 *
 * Specialisation comes from -D defines chosen by the host for each scene, and they
 * choose structure only (which kinds of force, how many, integer exponents):
 *   PRECISION_DOUBLE       state and force arithmetic in double (else float)
 *   HAS_LIFETIME           some particles can die: particle_death decides who is alive
 *   HAS_FIXED              some particles never move: particle_fixed says which
 * Every number a user could animate reaches the kernels at run time: the scene's forces
 * in one parameter buffer (force_params, packed by particles/params.py) and the step in
 * one step_params argument. Nothing physical is a literal in a kernel.
 */
#ifndef PARTICLES_COMMON_H
#define PARTICLES_COMMON_H

#ifdef PRECISION_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
typedef double4 real4;
#else
typedef float real;
typedef float4 real4;
#endif

/* Literals are doubles in C; casting keeps float kernels in float. */
#define R(x) ((real)(x))

/* The spacing of reals just above 1: distances this many times smaller than the lengths
 * they came from are rounding, not geometry. */
#ifdef PRECISION_DOUBLE
#define REAL_EPSILON DBL_EPSILON
#else
#define REAL_EPSILON FLT_EPSILON
#endif

/* The numbers of one integration step, passed by value to every kernel of a step
 * (particles/params.py, step_dtype, is the host's copy of this layout). */
typedef struct {
    real dt;          /* this step */
    real dt_prev;     /* the step before (position Verlet's time correction) */
    real time;        /* simulated time at the start of this step */
    uint step_index;  /* steps taken so far (low 32 bits): the noise streams' counter */
    int frame;        /* the frame being simulated, counted from 0: who is alive */
    uint seed_lo;     /* the scene's 64-bit seed */
    uint seed_hi;
} step_params;

/* A slot holds a live particle when it lies below the count and its death frame
 * (frames are counted from 0; a negative death frame means immortal) is still ahead. */
#ifdef HAS_LIFETIME
#define PARTICLE_ALIVE(death, i, frame) ((death)[i] < 0 || (frame) < (death)[i])
#else
#define PARTICLE_ALIVE(death, i, frame) (1)
#endif

/* The unit vector of v given its length d, or zero where d is zero: a particle sitting
 * exactly on a force point feels no force instead of a NaN (the original normalised
 * a zero vector there). */
inline real4 unit_or_zero(real4 v, real d)
{
    return d > R(0) ? v * (R(1) / d) : (real4)(R(0));
}

/* A counter-based hash (a 32-bit avalanche mix): the same (seed, particle, step, k)
 * always gives the same number, whatever the device's scheduling. */
inline uint hash_u32(uint x)
{
    x ^= x >> 16; x *= 0x7feb352dU;
    x ^= x >> 15; x *= 0x846ca68bU;
    x ^= x >> 16;
    return x;
}

/* The random streams' key: both halves of the 64-bit seed, mixed (seeds 5 and
 * 2^32 + 5 give different streams). The high half is hashed, not just xored, so that
 * nearby seeds do not pair up (lo ^ hi would make (1, 4) and (0, 5) one stream); the key
 * is 32 bits, and as hash_u32 is a bijection, seeds sharing their low half never share
 * it (particles/forces/turbulence.py, stream_seed, is the host's copy; tests/test_seeds.py). */
inline uint stream_seed(uint seed_lo, uint seed_hi)
{
    return seed_lo ^ hash_u32(seed_hi ^ 0x9e3779b9U);
}

#endif
