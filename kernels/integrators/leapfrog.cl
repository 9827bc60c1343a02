/* Leapfrog in its kick-drift-kick form (velocity Verlet), second order, symplectic and
 * time-reversible:
 *
 *     v_half = v + a(p) * dt / 2             (kick_drift)
 *     p_next = p + v_half * dt               (kick_drift)
 *     v_next = v_half + a(p_next) * dt / 2   (kick, after the pair forces at p_next)
 *
 * Two kernels because pairwise forces at p_next need every particle's p_next first.
 */
#include "integrators/integrator.h"

__kernel void kick_drift(INTEGRATOR_ARGS)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_vel = particle_motion;
    const real4 p = particle_pos[gid];
    const real4 v_half = particle_vel[gid] + ACCEL_AT(p, gid) * (dt * R(0.5));
    particle_pos[gid] = moved(p, v_half * dt);
    particle_vel[gid] = v_half;
}

__kernel void kick(INTEGRATOR_ARGS)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_vel = particle_motion;
    particle_vel[gid] = particle_vel[gid] + ACCEL_AT(particle_pos[gid], gid) * (dt * R(0.5));
}
