/* Looks for a broken state (state_check.h): counts live particles whose position is not
 * finite (flags[0]) or has exploded past `limit` (flags[1]). Simulation.check() and a run
 * that writes nothing use this; before a written frame, project.cl does the same check
 * on its own pass over the positions.
 *
 * LANES particles per work item (lanes.h); buffers hold whole groups.
 */
#include "state_check.h"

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
    check_lanes(pload(particle_pos, base), alive, base, count, frame, limit, particle_pos,
                particle_death, flags);
}
