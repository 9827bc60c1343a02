/* Shared definitions for every kernel file.
 *
 * Specialisation comes from -D defines chosen by the host for each scene:
 *   PRECISION_DOUBLE       state and force arithmetic in double (else float)
 *   HAS_LIFETIME           some particles can die: particle_death decides who is alive
 *   HAS_FIXED              some particles never move: particle_fixed says which
 * Physical constants come in as defines too (GRAVITATIONAL_CONSTANT ...); nothing
 * physical is a literal in a kernel.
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

/* Literals and defines are doubles in C; casting keeps float kernels in float. */
#define R(x) ((real)(x))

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

#endif
