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
    const uint gid = get_global_id(0);
    RETURN_UNLESS_ALIVE(gid)
    __global real4 *particle_vel = particle_motion;
    const real4 x = particle_pos[gid];
    const real4 v = particle_vel[gid];
#ifdef HAS_FIXED
    if (particle_fixed[gid]) {
        /* Fixed particles still pull on the others at every stage. */
        if (stage < 3) {
            particle_stage_pos[gid] = x;
            particle_stage_vel[gid] = v;
        }
        return;
    }
#endif
    const real4 xs = stage == 0 ? x : particle_stage_pos[gid];
    const real4 vs = stage == 0 ? v : particle_stage_vel[gid];
    const real4 a = ACCEL_AT(xs, gid);
    if (stage == 0) {
        particle_rk_dx[gid] = vs;
        particle_rk_dv[gid] = a;
    } else if (stage < 3) {
        particle_rk_dx[gid] += vs * R(2);
        particle_rk_dv[gid] += a * R(2);
    }
    if (stage < 3) {
        const real h = stage == 2 ? dt : dt * R(0.5);
        particle_stage_pos[gid] = moved(x, vs * h);
        particle_stage_vel[gid] = v + a * h;
    } else {
        const real sixth = dt / R(6);
        particle_pos[gid] = moved(x, (particle_rk_dx[gid] + vs) * sixth);
        particle_vel[gid] = v + (particle_rk_dv[gid] + a) * sixth;
    }
}
