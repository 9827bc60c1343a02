/* The projection step of the render pipeline: every slot's screen record (camera.h)
 * into particle_screen, which is all the rasterisers (render.cl, render_splat.cl) read.
 * Dead slots get w = 0 here, so no rasteriser needs to know about lifetimes.
 *
 * The same pass over the positions checks the state (state_check.h: non-finite or
 * exploded live particles counted into flags), which every written frame needs before
 * it may be drawn: one read of the positions instead of two.
 *
 * LANES particles per work item (lanes.h), like the integrators: a memory-bound pass
 * (one real4 read and one written per particle). A group that straddles the count goes
 * lane by lane, reading nothing past it: the host may pass buffers of exactly count
 * slots (an upload of host positions, a death buffer).
 *
 * MOTION_BLUR (render.motionBlur with more than one sample): each slot is projected at
 * a time offset along its velocity, p + vscale * (m - pscale * p) with m its motion
 * record: position Verlet's previous position (pscale 1, vscale -t / dt_prev, so the
 * difference m - p is taken exactly before it is scaled) or the velocity itself
 * (pscale 0, vscale t). The host runs it once per sample, each into its own range of
 * the screen buffer (from screen_offset), and rasterises them together (a tinted scene's
 * tint pass runs per sample too, into the matching range of its weights: tint.cl).
 * The state check reads the positions as they are, not the displaced ones.
 *
 * DEPTH_OF_FIELD: each record's disc is widened by the thin lens (camera.h's
 * camera_defocus, from the lens argument, last).
 */
#ifdef MOTION_BLUR
#define LANES_UNALIGNED_STORE
#endif
#include "camera.h"
#include "state_check.h"

#pragma OPENCL FP_CONTRACT OFF

#ifdef MOTION_BLUR
#define BLUR_ARGS , __global const real4 *particle_motion, const real pscale, const real vscale
/* The position drawn for one sample: x, y, z moved along the velocity. */
inline pvec blur_displace(pvec p, pvec m, real pscale, real vscale)
{
    p.x = p.x + vscale * (m.x - pscale * p.x);
    p.y = p.y + vscale * (m.y - pscale * p.y);
    p.z = p.z + vscale * (m.z - pscale * p.z);
    return p;
}
#if LANES > 1
inline real4 blur_displace_one(real4 p, real4 m, real pscale, real vscale)
{
    p.x = p.x + vscale * (m.x - pscale * p.x);
    p.y = p.y + vscale * (m.y - pscale * p.y);
    p.z = p.z + vscale * (m.z - pscale * p.z);
    return p;
}
#endif
#define BLUR_ONE(p, i) blur_displace_one((p), particle_motion[i], pscale, vscale)
#define BLUR_PASS , particle_motion, pscale, vscale
#else
#define BLUR_ARGS
#define BLUR_ONE(p, i) (p)
#define BLUR_PASS
#endif

#ifdef DEPTH_OF_FIELD
#define LENS_ARGS , const lens_t lens
#define LENS_PASS , lens
#define DEFOCUS(s) camera_defocus((s), lens)
#define DEFOCUS_ONE(s) camera_defocus_one((s), lens)
#else
#define LENS_ARGS
#define LENS_PASS
#define DEFOCUS(s) (s)
#define DEFOCUS_ONE(s) (s)
#endif

#if LANES > 1
/* One slot of a straddling group, with the operations of the vector path. */
inline real4 project_one(__global const real4 *particle_pos,
                         __global const int *particle_death, uint i, int frame,
                         camera_t c, real limit, __global int *flags BLUR_ARGS LENS_ARGS)
{
    const real4 p = particle_pos[i];
    const int alive = PARTICLE_ALIVE(particle_death, i, frame);
    if (alive)
        check_one(p, limit, flags);
    return DEFOCUS_ONE(camera_project_one(BLUR_ONE(p, i), c, alive));
}
#endif

__kernel void project(__global const real4 *particle_pos,
                      __global const int *particle_death,
                      const uint count,
                      const int frame,
                      const camera_t camera,
                      const real limit,
                      __global int *flags,
                      __global real4 *particle_screen BLUR_ARGS
#ifdef MOTION_BLUR
                      , const uint screen_offset
#endif
                      LENS_ARGS)
{
#ifdef MOTION_BLUR
    particle_screen += screen_offset;
#endif
    const uint base = get_global_id(0) * LANES;
    if (base >= count)
        return;
#if LANES > 1
    if (count - base < LANES) {
        for (uint i = base; i < count; ++i)
            particle_screen[i] = project_one(particle_pos, particle_death, i, frame, camera,
                                             limit, flags BLUR_PASS LENS_PASS);
        return;
    }
#endif
    const lane_uint idx = base + LANE_IOTA;
    const lane_mask alive = lanes_alive(idx, count, base, particle_death, frame);
    const pvec p = pload(particle_pos, base);
    check_lanes(p, alive, base, count, frame, limit, particle_pos, particle_death, flags);
#ifdef MOTION_BLUR
    const pvec drawn = blur_displace(p, pload(particle_motion, base), pscale, vscale);
#else
    const pvec drawn = p;
#endif
    pstore(particle_screen, base, DEFOCUS(camera_project(drawn, camera, alive)));
}
