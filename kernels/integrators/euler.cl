/* Explicit (forward) Euler, first order, not symplectic: energy grows on orbits.
 *
 *     p_next = p + v * dt
 *     v_next = v + a(p) * dt
 */
#include "forces.h"
#pragma OPENCL FP_CONTRACT OFF

__kernel void integrate(__global real4 *particle_pos,
                        __global real4 *particle_vel,
                        __global const int *particle_death,
                        __global const uchar *particle_fixed,
                        __global const real4 *particle_pair_accel,
                        __constant const real *force_params,
                        const uint count,
                        const int frame,
                        const real dt,
                        const uint step_index,
                        const uint seed)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    if (!PARTICLE_ALIVE(particle_death, gid, frame))
        return;
#ifdef HAS_FIXED
    if (particle_fixed[gid])
        return;
#endif
    const real4 p = particle_pos[gid];
    const real4 v = particle_vel[gid];
    const real4 a = total_accel(p, force_params, particle_pair_accel, gid, step_index, seed);
    real4 p_next = p + v * dt;
    p_next.w = p.w;
    particle_pos[gid] = p_next;
    particle_vel[gid] = v + a * dt;
}
