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
    LANE_GROUP(moving)
    __global real4 *particle_vel = particle_motion;
    const pvec p = pload(particle_pos, base);
    const pvec v = pload(particle_vel, base);
    pvec v_half = padd(v, pscale(ACCEL_AT(p, v), dt * R(0.5)));
    pvec p_next = pmoved(p, pscale(v_half, dt));
    COLLIDE(p, p_next, v_half);
    pstore_where(particle_pos, base, moving, p_next, p);
    pstore_where(particle_vel, base, moving, v_half, v);
}

__kernel void kick(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    __global real4 *particle_vel = particle_motion;
    const pvec v = pload(particle_vel, base);
    /* Velocity-dependent forces see the half-step velocity: v_next is what this
     * kick computes. */
    const pvec a = ACCEL_AT(pload(particle_pos, base), v);
    pstore_where(particle_vel, base, moving, padd(v, pscale(a, dt * R(0.5))), v);
}
