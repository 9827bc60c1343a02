/* The state check: live particles whose position is not finite (flags[0]) or whose
 * largest coordinate exceeds `limit` (flags[1]; beyond it d^2 overflows and every force
 * silently becomes zero). Used by check.cl, and by project.cl, whose pass over the
 * positions before a written frame does the check at the same time.
 *
 * On LANES particles at once (lanes.h), with comparisons only (isfinite and fabs are
 * out-of-line calls on PoCL; LANE_FINITE), and NaN fails every comparison. The rare
 * group holding a broken particle recounts its lanes one by one and adds to the flags;
 * a healthy state makes no atomic operation.
 */
#ifndef PARTICLES_STATE_CHECK_H
#define PARTICLES_STATE_CHECK_H

#include "lanes.h"

/* One slot's part of the check (the recount, and straddling groups). */
inline void check_one(real4 q, real limit, __global int *flags)
{
    if (!(isfinite(q.x) && isfinite(q.y) && isfinite(q.z)))
        atomic_inc(&flags[0]);
    else if (fmax(fabs(q.x), fmax(fabs(q.y), fabs(q.z))) > limit)
        atomic_inc(&flags[1]);
}

/* The check of a whole group: p holds its positions, alive its live lanes. */
inline void check_lanes(pvec p, lane_mask alive, uint base, uint count, int frame, real limit,
                        __global const real4 *particle_pos,
                        __global const int *particle_death, __global int *flags)
{
    const lane_mask finite = LANE_MASK(LANE_FINITE(p.x) & LANE_FINITE(p.y) & LANE_FINITE(p.z));
    const lane_mask within = LANE_MASK((p.x <= limit) & (p.x >= -limit) & (p.y <= limit) &
                                       (p.y >= -limit) & (p.z <= limit) & (p.z >= -limit));
    if (!lanes_any(alive & ~(finite & within)))
        return;
    for (uint i = base; i < base + LANES && i < count; ++i) {
        if (PARTICLE_ALIVE(particle_death, i, frame))
            check_one(particle_pos[i], limit, flags);
    }
}

#endif
