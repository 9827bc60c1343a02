/* Looks for a broken state before a frame is written: counts live particles whose
 * position is not finite (flags[0]) or whose largest coordinate exceeds `limit`
 * (flags[1]; beyond it d^2 overflows and every force silently becomes zero).
 *
 * LANES particles per work item (lanes.h), tested with comparisons only (isfinite and
 * fabs are out-of-line calls on PoCL; LANE_FINITE), and NaN fails every comparison.
 * The rare group holding a broken particle recounts its lanes one by one and adds to
 * the flags; a healthy state makes no atomic operation.
 */
#include "lanes.h"

__kernel void check_state(__global const real4 *particle_pos,
                          __global const int *particle_death,
                          const uint count,
                          const int frame,
                          const real limit,
                          __global int *flags)
{
    const uint base = get_global_id(0) * LANES;
    if (base >= count)
        return;
    const lane_uint idx = base + LANE_IOTA;
    const lane_mask alive = lanes_alive(idx, count, base, particle_death, frame);
    const pvec p = pload(particle_pos, base);
    const lane_mask finite = LANE_MASK(LANE_FINITE(p.x) & LANE_FINITE(p.y) & LANE_FINITE(p.z));
    const lane_mask within = LANE_MASK((p.x <= limit) & (p.x >= -limit) & (p.y <= limit) &
                                       (p.y >= -limit) & (p.z <= limit) & (p.z >= -limit));
    if (!lanes_any(alive & ~(finite & within)))
        return;
    for (uint i = base; i < base + LANES && i < count; ++i) {
        if (!PARTICLE_ALIVE(particle_death, i, frame))
            continue;
        const real4 q = particle_pos[i];
        if (!(isfinite(q.x) && isfinite(q.y) && isfinite(q.z)))
            atomic_inc(&flags[0]);
        else if (fmax(fabs(q.x), fmax(fabs(q.y), fabs(q.z))) > limit)
            atomic_inc(&flags[1]);
    }
}
