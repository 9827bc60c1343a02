/* What every integrator kernel shares: its arguments, in the order the host passes them
 * (src/particles/simulation.py, Simulation._integrator_args), and its guards.
 *
 * particle_motion is the second half of the state: the previous position for position
 * Verlet, the velocity for every other integrator. step holds the step's numbers (dt,
 * dt_prev, time, step index, frame, seed: common.h); force_params the scene's forces
 * (particles/params.py).
 *
 * Each work item integrates LANES consecutive particles (lanes.h; the host launches
 * ceil(count / LANES) work items). LANE_GROUP opens a kernel: it leaves work items
 * past the count, and defines base (the first slot), idx (each lane's slot), alive
 * (lanes below the count whose particle lives), moving (alive and not fixed) and the
 * step's dt, frame, step_index and seed. Stores then go through
 * pstore_where(..., moving, ...), so masked lanes keep their slots' values bit for bit.
 */
#ifndef PARTICLES_INTEGRATOR_H
#define PARTICLES_INTEGRATOR_H

#include "forces.h"

/* Contraction into fused multiply-adds would make results depend on the compiler. */
#pragma OPENCL FP_CONTRACT OFF

/* With emitter groups (GROUPS) the common arguments end with particle_group: each
 * particle's bit number in the forces' and colliders' masks (forces.h). */
#ifdef GROUPS
#define GROUP_ARG , __global const int *particle_group
#define GROUP_OF , LANE_LOAD_INT(particle_group, base)
#else
#define GROUP_ARG
#define GROUP_OF
#endif

#define INTEGRATOR_ARGS                                                              \
    __global real4 *particle_pos, __global real4 *particle_motion,                  \
    __global int *particle_death, __global const uchar *particle_fixed,             \
    __global const real4 *particle_pair_accel, __constant const real *force_params, \
    const uint count, const step_params step, __global uint *kill_count,            \
    __global uint *kill_list GROUP_ARG

/* Live lanes (lanes_alive, lanes.h) not fixed in place. */
inline lane_mask lanes_moving(lane_mask alive, uint base, __global const uchar *particle_fixed)
{
#ifdef HAS_FIXED
    return alive & LANE_MASK(LANE_LOAD_UCHAR(particle_fixed, base) == 0);
#else
    return alive;
#endif
}

/* Opens a kernel (see the top); returns early when no lane has anything to do. */
#define LANE_GROUP(which)                                                        \
    const uint base = get_global_id(0) * LANES;                                  \
    if (base >= count)                                                           \
        return;                                                                  \
    const real dt = step.dt;                                                     \
    const int frame = step.frame;                                                \
    const uint step_index = step.step_index;                                     \
    const uint seed = stream_seed(step.seed_lo, step.seed_hi);                   \
    const lane_uint idx = base + LANE_IOTA;                                      \
    const lane_mask alive = lanes_alive(idx, count, base, particle_death, frame); \
    const lane_mask moving = lanes_moving(alive, base, particle_fixed);          \
    if (!lanes_any(which))                                                       \
        return;

/* The acceleration at positions p, velocities v of this work item's particles, from
 * every force. Velocities are evaluated only where a force of the scene reads them. */
#ifdef FORCES_NEED_VELOCITY
#define ACCEL_AT(p, v)                                                                     \
    total_accel((p), (v), force_params, particle_pair_accel, base, idx, step_index, seed,   \
                step.time GROUP_OF)
#else
#define ACCEL_AT(p, v)                                                                     \
    total_accel((p), pzero(), force_params, particle_pair_accel, base, idx, step_index, seed, \
                step.time GROUP_OF)
#endif

/* The end of a step through the scene's colliders (colliders.h): COLLIDE(p0, p1, v) moves
 * p1 and v where a path p0 -> p1 met one, records kills, and gives the lanes it moved
 * (position Verlet sets their previous position from the new velocity). Without
 * colliders it is nothing at all. */
#ifdef COLLIDERS
#include "colliders.h"
inline lane_mask collide_step(pvec p0, pvec *p1, pvec *v, lane_mask active, uint base,
                              uint count, int frame, __global int *particle_death,
                              __global uint *kill_count, __global uint *kill_list,
                              __constant const real *force_params GROUP_PARAM)
{
    lane_mask killed = (lane_mask)(0);
    const lane_mask touched = collide_all(p0, p1, v, active, &killed, force_params
                                          GROUP_PASS);
    kill_lanes(killed & active, base, count, frame, particle_death, kill_count, kill_list);
    return touched;
}
#define COLLIDE(p0, p1, v)                                                                 \
    collide_step((p0), &(p1), &(v), moving, base, count, frame, particle_death, kill_count, \
                 kill_list, force_params GROUP_OF)
#else
#define COLLIDE(p0, p1, v) ((lane_mask)(0))
#endif

#endif
