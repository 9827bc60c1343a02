/* Position Verlet with Dummer's time correction (Dummer 2009, cited by the paper):
 *
 *     p_next = p + (p - p_prev) * dt / dt_prev + a * dt * (dt + dt_prev) / 2
 *
 * With a constant timestep (dt == dt_prev) the ratio is exactly 1 and
 * dt * (dt + dt_prev) / 2 is exactly dt * dt, so this is bit for bit the paper's
 * p_next = p + (p - p_prev) + a * dt^2. The state is the position and the previous
 * position; velocity is never stored. Fixed particles never move.
 */
#include "forces.h"

/* Contraction into fused multiply-adds would make the result depend on the compiler. */
#pragma OPENCL FP_CONTRACT OFF

__kernel void integrate(__global real4 *particle_pos,
                   __global real4 *particle_prev_pos,
                   __global const int *particle_death,
                   __global const uchar *particle_fixed,
                   __global const real4 *particle_pair_accel,
                   __constant const real *force_params,
                   const uint count,
                   const int frame,
                   const real dt,
                   const real dt_prev,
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
    const real4 q = particle_prev_pos[gid];
    const real4 a = total_accel(p, force_params, particle_pair_accel, gid, step_index, seed);
    const real ratio = dt / dt_prev;
    const real h2 = dt * (dt + dt_prev) * R(0.5);
    real4 next = p + (p - q) * ratio + a * h2;
    next.w = p.w;
    particle_prev_pos[gid] = p;
    particle_pos[gid] = next;
}

/* The start of a run from known velocities, second-order correct: the host uploads
 * p_prev = p - v * dt, and this adds a(p) * dt^2 / 2, so that the first step gives
 * p + v * dt + a * dt^2 / 2 (with p_prev = p - v * dt alone the method is only
 * first order globally). */
__kernel void verlet_start(__global const real4 *particle_pos,
                           __global real4 *particle_prev_pos,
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
    real4 q = particle_prev_pos[gid] + a * (dt * dt * R(0.5));
    q.w = particle_prev_pos[gid].w;
    particle_prev_pos[gid] = q;
}

/* a(p) of every live particle, for the velocity estimate v = (p - p_prev) / dt_prev
 * + a * dt_prev / 2 (second order, what velocity Verlet would carry); never launched
 * by the frame loop, only when velocities or energies are asked for. */
__kernel void acceleration(__global const real4 *particle_pos,
                           __global real4 *particle_accel,
                           __global const int *particle_death,
                           __global const real4 *particle_pair_accel,
                           __constant const real *force_params,
                           const uint count,
                           const int frame,
                           const uint step_index,
                           const uint seed)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    particle_accel[gid] = PARTICLE_ALIVE(particle_death, gid, frame)
        ? total_accel(particle_pos[gid], force_params, particle_pair_accel, gid, step_index, seed)
        : (real4)(R(0));
}
