/* Position Verlet with Dummer's time correction (Dummer 2009, cited by the paper):
 *
 *     p_next = p + (p - p_prev) * dt / dt_prev + a * dt * (dt + dt_prev) / 2
 *
 * With a constant timestep (dt == dt_prev) the ratio is exactly 1 and
 * dt * (dt + dt_prev) / 2 is exactly dt * dt, so this is bit for bit the paper's
 * p_next = p + (p - p_prev) + a * dt^2. The state is the position and the previous
 * position (particle_motion); velocity is never stored. Fixed particles never move.
 *
 * Velocity-dependent forces (FORCES_NEED_VELOCITY) get the backward difference
 *     v = (p - p_prev) / dt_prev,
 * first order: the velocity half a step back, the only one known before the step
 * (the same estimate pairwise.cl gives boids, VELOCITY_FROM_PREV).
 */
#include "integrators/integrator.h"

/* The velocity estimate of the top, for the lanes of p (0 for forces that read none). */
inline pvec verlet_velocity(pvec p, pvec q, real dt_prev)
{
    return pscale(psub(p, q), R(1) / dt_prev);
}

__kernel void integrate(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    const real dt_prev = step.dt_prev;
    __global real4 *particle_prev_pos = particle_motion;
    const pvec p = pload(particle_pos, base);
    const pvec q = pload(particle_prev_pos, base);
    const pvec a = ACCEL_AT(p, verlet_velocity(p, q, dt_prev));
    const real ratio = dt / dt_prev;
    const real h2 = dt * (dt + dt_prev) * R(0.5);
    /* Summed left to right, as the paper's formula reads: (p + (p - q)) + a dt^2. */
    pvec next = padd(padd(p, pscale(psub(p, q), ratio)), pscale(a, h2));
    next.w = p.w;
#ifdef COLLIDERS
    /* Where a collider moved the end, the previous position follows the new velocity:
     * p_prev = p_next - v dt (the bounce reflects it too). */
    pvec vel = pscale(psub(next, p), R(1) / dt);
    const lane_mask hit = COLLIDE(p, next, vel);
    const pvec prev = pselect(p, psub(next, pscale(vel, dt)), hit);
#else
    const pvec prev = p;
#endif
    pstore_where(particle_prev_pos, base, moving, prev, q);
    pstore_where(particle_pos, base, moving, next, p);
}

/* The start of a run from known velocities, second-order correct: the host uploads
 * p_prev = p - v * dt, and this adds a(p) * dt^2 / 2, so that the first step gives
 * p + v * dt + a * dt^2 / 2 (with p_prev = p - v * dt alone the method is only
 * first order globally). Velocity-dependent forces see v = (p - p_prev) / dt. */
__kernel void verlet_start(INTEGRATOR_ARGS)
{
    LANE_GROUP(moving)
    __global real4 *particle_prev_pos = particle_motion;
    const pvec q = pload(particle_prev_pos, base);
    const pvec p = pload(particle_pos, base);
    const pvec a = ACCEL_AT(p, verlet_velocity(p, q, dt));
    pstore_where(particle_prev_pos, base, moving, pmoved(q, pscale(a, dt * dt * R(0.5))), q);
}

/* a(p) of every live particle into particle_accel, 0 for the others below the count,
 * for the velocity estimate v = (p - p_prev) / dt_prev + a * dt_prev / 2 (second order:
 * what velocity Verlet carries); never launched by the frame loop, only when
 * velocities are asked for. */
__kernel void acceleration(INTEGRATOR_ARGS, __global real4 *particle_accel)
{
    LANE_GROUP(LANE_MASK(idx < count))
    const pvec p = pload(particle_pos, base);
    const pvec a = pselect(pzero(), ACCEL_AT(p, verlet_velocity(p, pload(particle_motion, base),
                                                                step.dt_prev)), alive);
    pstore_where(particle_accel, base, LANE_MASK(idx < count), a,
                 pload(particle_accel, base));
}
