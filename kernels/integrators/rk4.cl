/* Classical fourth-order Runge-Kutta for x'' = a(x), as four stages (stage = 0..3) so
 * that pairwise forces can be evaluated at every stage's positions in between:
 *
 *     k1 = (v,                a(x))
 *     k2 = (v + dt/2 * k1v,   a(x + dt/2 * k1x))
 *     k3 = (v + dt/2 * k2v,   a(x + dt/2 * k2x))
 *     k4 = (v + dt   * k3v,   a(x + dt   * k3x))
 *     x_next = x + dt/6 * (k1x + 2 k2x + 2 k3x + k4x)
 *     v_next = v + dt/6 * (k1v + 2 k2v + 2 k3v + k4v)
 *
 * particle_stage_pos / particle_stage_vel hold the point where the next stage evaluates
 * (stage 0 evaluates at the state itself); particle_rk_dx / particle_rk_dv accumulate
 * the weighted sums. Noise, if any, uses one hash per step so all stages see one force.
 */
#include "integrators/integrator.h"

__kernel void rk4_stage(INTEGRATOR_ARGS,
                        __global real4 *particle_stage_pos,
                        __global real4 *particle_stage_vel,
                        __global real4 *particle_rk_dx,
                        __global real4 *particle_rk_dv,
                        const int stage)
{
    LANE_GROUP(alive)
    __global real4 *particle_vel = particle_motion;
    const pvec x = pload(particle_pos, base);
    const pvec v = pload(particle_vel, base);
    const pvec old_xs = pload(particle_stage_pos, base);
    const pvec old_vs = pload(particle_stage_vel, base);
    const pvec xs = stage == 0 ? x : old_xs;
    const pvec vs = stage == 0 ? v : old_vs;
    const pvec a = ACCEL_AT(xs, vs);
    const pvec dx = pload(particle_rk_dx, base);
    const pvec dv = pload(particle_rk_dv, base);
    if (stage == 0) {
        pstore_where(particle_rk_dx, base, moving, vs, dx);
        pstore_where(particle_rk_dv, base, moving, a, dv);
    } else if (stage < 3) {
        pstore_where(particle_rk_dx, base, moving, padd(dx, pscale(vs, R(2))), dx);
        pstore_where(particle_rk_dv, base, moving, padd(dv, pscale(a, R(2))), dv);
    }
    if (stage < 3) {
        const real h = stage == 2 ? dt : dt * R(0.5);
        /* Fixed particles still pull on the others at every stage: their stage point
         * is the state itself. */
        const pvec next_xs = pselect(x, pmoved(x, pscale(vs, h)), moving);
        const pvec next_vs = pselect(v, padd(v, pscale(a, h)), moving);
        pstore_where(particle_stage_pos, base, alive, next_xs, old_xs);
        pstore_where(particle_stage_vel, base, alive, next_vs, old_vs);
    } else {
        const real sixth = dt / R(6);
        pvec x_next = pmoved(x, pscale(padd(dx, vs), sixth));
        pvec v_next = padd(v, pscale(padd(dv, a), sixth));
        COLLIDE(x, x_next, v_next);
        pstore_where(particle_pos, base, moving, x_next, x);
        pstore_where(particle_vel, base, moving, v_next, v);
    }
}
