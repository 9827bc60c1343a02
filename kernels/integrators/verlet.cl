/* Position Verlet with Dummer's time correction (Dummer 2009, cited by the paper):
 *
 *     p_next = p + (p - p_prev) * dt / dt_prev + a * dt * (dt + dt_prev) / 2
 *
 * With a constant timestep (dt == dt_prev) the ratio is exactly 1 and
 * dt * (dt + dt_prev) / 2 is exactly dt * dt, so this is bit for bit the paper's
 * p_next = p + (p - p_prev) + a * dt^2. The state is the position and the previous
 * position (particle_motion); velocity is never stored. Fixed particles never move.
 */
#include "integrators/integrator.h"

__kernel void integrate(INTEGRATOR_ARGS, const real dt_prev)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_prev_pos = particle_motion;
    const real4 p = particle_pos[gid];
    const real4 q = particle_prev_pos[gid];
    const real4 a = ACCEL_AT(p, gid);
    const real ratio = dt / dt_prev;
    const real h2 = dt * (dt + dt_prev) * R(0.5);
    /* Summed left to right, as the paper's formula reads: (p + (p - q)) + a dt^2. */
    real4 next = p + (p - q) * ratio + a * h2;
    next.w = p.w;
    particle_prev_pos[gid] = p;
    particle_pos[gid] = next;
}

/* The start of a run from known velocities, second-order correct: the host uploads
 * p_prev = p - v * dt, and this adds a(p) * dt^2 / 2, so that the first step gives
 * p + v * dt + a * dt^2 / 2 (with p_prev = p - v * dt alone the method is only
 * first order globally). */
__kernel void verlet_start(INTEGRATOR_ARGS)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_prev_pos = particle_motion;
    particle_prev_pos[gid] = moved(particle_prev_pos[gid],
                                   ACCEL_AT(particle_pos[gid], gid) * (dt * dt * R(0.5)));
}

/* a(p) of every live particle into particle_accel, for the velocity estimate
 * v = (p - p_prev) / dt_prev + a * dt_prev / 2 (second order: what velocity Verlet
 * carries); never launched by the frame loop, only when velocities are asked for. */
__kernel void acceleration(INTEGRATOR_ARGS, __global real4 *particle_accel)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    particle_accel[gid] = PARTICLE_ALIVE(particle_death, gid, frame)
        ? ACCEL_AT(particle_pos[gid], gid)
        : (real4)(R(0));
}
