/* Explicit (forward) Euler, first order, not symplectic: energy grows on orbits.
 *
 *     p_next = p + v * dt
 *     v_next = v + a(p) * dt
 */
#include "integrators/integrator.h"

__kernel void integrate(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    __global real4 *particle_vel = particle_motion;
    const pvec p = pload(particle_pos, base);
    const pvec v = pload(particle_vel, base);
    const pvec a = ACCEL_AT(p, v);
    pvec p_next = pmoved(p, pscale(v, dt));
    pvec v_next = padd(v, pscale(a, dt));
    COLLIDE(p, p_next, v_next);
    pstore_where(particle_pos, base, moving, p_next, p);
    pstore_where(particle_vel, base, moving, v_next, v);
}
