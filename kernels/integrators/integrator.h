/* What every integrator kernel shares: its arguments, in the order the host passes them
 * (src/particles/simulation.py, Simulation._integrator_kernel), and its guards.
 *
 * particle_motion is the second half of the state: the previous position for position
 * Verlet, the velocity for every other integrator.
 */
#ifndef PARTICLES_INTEGRATOR_H
#define PARTICLES_INTEGRATOR_H

#include "forces.h"

/* Contraction into fused multiply-adds would make results depend on the compiler. */
#pragma OPENCL FP_CONTRACT OFF

#define INTEGRATOR_ARGS                                                              \
    __global real4 *particle_pos, __global real4 *particle_motion,                  \
    __global const int *particle_death, __global const uchar *particle_fixed,       \
    __global const real4 *particle_pair_accel, __constant const real *force_params, \
    const uint count, const int frame, const real dt, const uint step_index,        \
    const uint seed

/* Leave the kernel for slots past the count and for dead particles. */
#define RETURN_UNLESS_ALIVE(gid)                          \
    if ((gid) >= count)                                   \
        return;                                           \
    if (!PARTICLE_ALIVE(particle_death, (gid), frame))    \
        return;

/* ... and for fixed particles, which never move. */
#ifdef HAS_FIXED
#define RETURN_UNLESS_MOVING(gid) \
    RETURN_UNLESS_ALIVE(gid)      \
    if (particle_fixed[gid])      \
        return;
#else
#define RETURN_UNLESS_MOVING(gid) RETURN_UNLESS_ALIVE(gid)
#endif

/* The acceleration at position p of particle gid, from every force of the scene. */
#define ACCEL_AT(p, gid) total_accel((p), force_params, particle_pair_accel, (gid), step_index, seed)

/* The new position keeps w (unused, 0) as it was. */
inline real4 moved(real4 p, real4 delta)
{
    real4 q = p + delta;
    q.w = p.w;
    return q;
}

#endif
