/* Symplectic (semi-implicit) Euler, first order but symplectic: the velocity is kicked
 * first and the position drifts with the new velocity.
 *
 *     v_next = v + a(p) * dt
 *     p_next = p + v_next * dt
 */
#include "integrators/integrator.h"

__kernel void integrate(INTEGRATOR_ARGS)
{
    const uint gid = get_global_id(0);
    RETURN_UNLESS_MOVING(gid)
    __global real4 *particle_vel = particle_motion;
    const real4 p = particle_pos[gid];
    const real4 v_next = particle_vel[gid] + ACCEL_AT(p, gid) * dt;
    particle_pos[gid] = moved(p, v_next * dt);
    particle_vel[gid] = v_next;
}
