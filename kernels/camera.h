/* Cameras: a particle's screen position, depth and disc radius (particles/render/camera.py
 * computes the same in NumPy, and packs the camera argument).
 *
 * Screen coordinates are in pixels: column u and row v with pixel centres at integers,
 * row 0 at the top. The camera argument is a real16 of numbers (run time, so that a
 * camera may move); which projection is structure:
 *   CAMERA_ORTHOGRAPHIC  the paper's view onto xy, down -z with +y up:
 *                        s0, s1 the view centre (cx, cy), s2 = 1 / pixel size,
 *                        s3, s4 the pixel offsets w/2 - 1/2 and h/2 - 1/2,
 *                        s5 the disc radius in pixels (epsilon / pixel size);
 *                        depth is -z.
 */
#ifndef PARTICLES_CAMERA_H
#define PARTICLES_CAMERA_H

#include "lanes.h"

#if !defined(CAMERA_ORTHOGRAPHIC)
#error "define the camera's projection (CAMERA_ORTHOGRAPHIC)"
#endif

#ifdef PRECISION_DOUBLE
typedef double16 camera_t;
#else
typedef float16 camera_t;
#endif

/* The screen record of live lanes with position p: (u, v, depth, radius in pixels). The
 * rasterisers read w: > 0 a disc to draw, 0 nothing (a dead slot, or a particle the
 * camera cannot see), < 0 a live particle whose position is not finite (counted,
 * never drawn). Far particles may overflow u or v to infinity: the rasterisers'
 * range tests reject those. */
inline pvec camera_project(pvec p, camera_t c, lane_mask alive)
{
    const lane u = (p.x - c.s0) * c.s2 + c.s3;
    const lane v = -(p.y - c.s1) * c.s2 + c.s4;
    const lane_mask finite = LANE_MASK(LANE_FINITE(p.x) & LANE_FINITE(p.y));
    const lane w = LANE_SELECT((lane)(R(0)),
                               LANE_SELECT((lane)(R(-1)), (lane)(c.s5), finite), alive);
    return pvec_of(u, v, -p.z, w);
}

#endif
