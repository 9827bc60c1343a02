/* Symplectic (semi-implicit) Euler, first order but symplectic: the velocity is kicked
 * first and the position drifts with the new velocity.
 *
 *     v_next = v + a(p) * dt
 *     p_next = p + v_next * dt
 */
#include "integrators/integrator.h"

__kernel void integrate(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    __global real4 *particle_vel = particle_motion;
    const pvec p = pload(particle_pos, base);
    const pvec v = pload(particle_vel, base);
    pvec v_next = padd(v, pscale(ACCEL_AT(p, v), dt));
    pvec p_next = pmoved(p, pscale(v_next, dt));
    COLLIDE(p, p_next, v_next);
    pstore_where(particle_pos, base, moving, p_next, p);
    pstore_where(particle_vel, base, moving, v_next, v);
}
