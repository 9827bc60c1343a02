/* Writes newly emitted particles into their slots.
 *
 * The emitter manager on the host chooses the slots (reusing dead ones first) and
 * uploads only the newborns: per particle one real4 position (w: mass), one real4 of
 * motion (the previous position for position Verlet, else the velocity) and an
 * (slot, death frame) int pair; for scenes whose look needs them (particles/render/
 * look.py), its emitter's colour and index (PARTICLE_COLORS) and its birth time
 * (PARTICLE_BIRTHS); with emitter groups, its bit number in the group masks
 * (GROUPS: the emitter's index + 1). Nothing else of the state crosses to the device.
 */
#include "common.h"

__kernel void spawn(__global real4 *particle_pos,
                    __global real4 *particle_motion,
                    __global real *particle_mass,
                    __global int *particle_death,
                    __global const real4 *new_pos_mass,
                    __global const real4 *new_motion,
                    __global const int2 *new_slot_death,
                    const uint n_new,
                    __global real4 *particle_color,
                    __global const real4 *new_color,
                    __global real *particle_birth,
                    __global const real *new_birth,
                    __global int *particle_group,
                    __global const int *new_group)
{
    const uint gid = get_global_id(0);
    if (gid >= n_new)
        return;
    const int2 sd = new_slot_death[gid];
    const real4 pm = new_pos_mass[gid];
    particle_pos[sd.x] = (real4)(pm.x, pm.y, pm.z, R(0));
    particle_motion[sd.x] = new_motion[gid];
    particle_mass[sd.x] = pm.w;
#ifdef HAS_LIFETIME
    particle_death[sd.x] = sd.y;
#endif
#ifdef PARTICLE_COLORS
    particle_color[sd.x] = new_color[gid];
#endif
#ifdef PARTICLE_BIRTHS
    particle_birth[sd.x] = new_birth[gid];
#endif
#ifdef GROUPS
    particle_group[sd.x] = new_group[gid];
#endif
}
