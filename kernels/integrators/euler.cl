/* Explicit (forward) Euler, first order, not symplectic: energy grows on orbits.
 *
 *     p_next = p + v * dt
 *     v_next = v + a(p) * dt
 */
#include "integrators/integrator.h"

__kernel void integrate(INTEGRATOR_ARGS)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_vel = particle_motion;
    const real4 p = particle_pos[gid];
    const real4 v = particle_vel[gid];
    const real4 a = ACCEL_AT(p, gid);
    particle_pos[gid] = moved(p, v * dt);
    particle_vel[gid] = v + a * dt;
}
