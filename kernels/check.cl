/* Looks for a broken state before a frame is written: counts live particles whose
 * position is not finite (flags[0]) or whose largest coordinate exceeds `limit`
 * (flags[1]; beyond it d^2 overflows and every force silently becomes zero). */
#include "common.h"

__kernel void check_state(__global const real4 *particle_pos,
                          __global const int *particle_death,
                          const uint count,
                          const int frame,
                          const real limit,
                          __global int *flags)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    if (!PARTICLE_ALIVE(particle_death, gid, frame))
        return;
    const real4 p = particle_pos[gid];
    if (!(isfinite(p.x) && isfinite(p.y) && isfinite(p.z)))
        atomic_inc(&flags[0]);
    else if (fmax(fabs(p.x), fmax(fabs(p.y), fabs(p.z))) > limit)
        atomic_inc(&flags[1]);
}
