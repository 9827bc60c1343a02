/* Leapfrog in its kick-drift-kick form (velocity Verlet), second order, symplectic and
 * time-reversible:
 *
 *     v_half = v + a(p) * dt / 2             (kick_drift)
 *     p_next = p + v_half * dt               (kick_drift)
 *     v_next = v_half + a(p_next) * dt / 2   (kick, after the pair forces at p_next)
 *
 * Two kernels because pairwise forces at p_next need every particle's p_next first.
 */
#include "forces.h"
#pragma OPENCL FP_CONTRACT OFF

__kernel void kick_drift(__global real4 *particle_pos,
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
    const real4 a = total_accel(p, force_params, particle_pair_accel, gid, step_index, seed);
    const real4 v_half = particle_vel[gid] + a * (dt * R(0.5));
    real4 p_next = p + v_half * dt;
    p_next.w = p.w;
    particle_pos[gid] = p_next;
    particle_vel[gid] = v_half;
}

__kernel void kick(__global real4 *particle_pos,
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
    const real4 a = total_accel(particle_pos[gid], force_params, particle_pair_accel, gid,
                                step_index, seed);
    particle_vel[gid] = particle_vel[gid] + a * (dt * R(0.5));
}
