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
    LANE_GROUP(moving)
    __global real4 *particle_prev_pos = particle_motion;
    const pvec p = pload(particle_pos, base);
    const pvec q = pload(particle_prev_pos, base);
    const pvec a = ACCEL_AT(p);
    const real ratio = dt / dt_prev;
    const real h2 = dt * (dt + dt_prev) * R(0.5);
    /* Summed left to right, as the paper's formula reads: (p + (p - q)) + a dt^2. */
    pvec next = padd(padd(p, pscale(psub(p, q), ratio)), pscale(a, h2));
    next.w = p.w;
    pstore_where(particle_prev_pos, base, moving, p, q);
    pstore_where(particle_pos, base, moving, next, p);
}

/* The start of a run from known velocities, second-order correct: the host uploads
 * p_prev = p - v * dt, and this adds a(p) * dt^2 / 2, so that the first step gives
 * p + v * dt + a * dt^2 / 2 (with p_prev = p - v * dt alone the method is only
 * first order globally). */
__kernel void verlet_start(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    __global real4 *particle_prev_pos = particle_motion;
    const pvec q = pload(particle_prev_pos, base);
    const pvec a = ACCEL_AT(pload(particle_pos, base));
    pstore_where(particle_prev_pos, base, moving, pmoved(q, pscale(a, dt * dt * R(0.5))), q);
}

/* a(p) of every live particle into particle_accel, 0 for the others below the count,
 * for the velocity estimate v = (p - p_prev) / dt_prev + a * dt_prev / 2 (second order:
 * what velocity Verlet carries); never launched by the frame loop, only when
 * velocities are asked for. */
__kernel void acceleration(INTEGRATOR_ARGS, __global real4 *particle_accel)
{
    LANE_GROUP(LANE_MASK(idx < count))
    const pvec a = pselect(pzero(), ACCEL_AT(pload(particle_pos, base)), alive);
    pstore_where(particle_accel, base, LANE_MASK(idx < count), a,
                 pload(particle_accel, base));
}
