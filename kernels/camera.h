/* Cameras: a particle's screen position, depth and disc radius (particles/render/camera.py
 * computes the same in NumPy, and packs the camera argument).
 *
 * Screen coordinates are in pixels: column u and row v with pixel centres at integers,
 * row 0 at the top. The camera argument is a real16 of numbers (run time, so that a
 * camera may move): s0-s2 its position, s3-s5 its right, s6-s8 its up and s9-sb its
 * forward unit vectors; sc pixels per unit, sd and se the pixel offsets (w - 1) / 2 and
 * (h - 1) / 2, sf the disc radius in pixels (orthographic) or that times the depth
 * (perspective); components past s9 are named in hex, as OpenCL does. With d = p - position: x_c = d.r, y_c = d.u, depth z_c = d.f. Which
 * projection is structure:
 *   CAMERA_ORTHOGRAPHIC  u = x_c sc + sd, v = -y_c sc + se, radius sf; with CAMERA_XY
 *                        the original's view onto xy (the camera at (cx, cy, 0) looking
 *                        down -z): x_c = dx, y_c = dy, depth -z exactly, and a particle
 *                        whose z alone is not finite is still drawn;
 *   CAMERA_PERSPECTIVE   u = x_c / z_c sc + sd, v = -y_c / z_c sc + se, radius
 *                        sf / z_c; drawn only where z_c > epsilon (= sf / sc): in
 *                        front of the camera by more than a disc's radius.
 * DEPTH_OF_FIELD (a perspective camera with fStop and focusDistance; camera.py has the
 * thin-lens model): camera_defocus widens each drawn disc after the projection, from
 * the lens argument, a lens_t (two reals): s0 the focus distance s, s1 the blur circle's radius in
 * pixels per unit of |z_c - s| / z_c. The radius becomes sqrt(r^2 + b^2), b that blur
 * radius, and stays r bit for bit where b is 0 (a particle at the focus); the light
 * weight (r / r_new)^2 is the rasteriser's to compute, from r = sf / z_c again.
 */
#ifndef PARTICLES_CAMERA_H
#define PARTICLES_CAMERA_H

#include "lanes.h"

#if !defined(CAMERA_ORTHOGRAPHIC) && !defined(CAMERA_PERSPECTIVE)
#error "define the camera's projection (CAMERA_ORTHOGRAPHIC or CAMERA_PERSPECTIVE)"
#endif

#ifdef PRECISION_DOUBLE
typedef double16 camera_t;
typedef double2 lens_t;
#else
typedef float16 camera_t;
typedef float2 lens_t;
#endif

/* The screen record of live lanes with position p: (u, v, depth, radius in pixels). The
 * rasterisers read w: > 0 a disc to draw, 0 nothing (a dead slot, or a particle the
 * camera cannot see), < 0 a live particle whose position is not finite (counted,
 * never drawn). Far particles may overflow u or v to infinity: the rasterisers'
 * range tests reject those. */
inline pvec camera_project(pvec p, camera_t c, lane_mask alive)
{
    const lane dx = p.x - c.s0, dy = p.y - c.s1, dz = p.z - c.s2;
#ifdef CAMERA_XY
    const lane xc = dx, yc = dy, zc = -dz;
    const lane_mask finite = LANE_MASK(LANE_FINITE(p.x) & LANE_FINITE(p.y));
#else
    const lane xc = dx * c.s3 + dy * c.s4 + dz * c.s5;
    const lane yc = dx * c.s6 + dy * c.s7 + dz * c.s8;
    const lane zc = dx * c.s9 + dy * c.sa + dz * c.sb;
    const lane_mask finite =
        LANE_MASK(LANE_FINITE(p.x) & LANE_FINITE(p.y) & LANE_FINITE(p.z));
#endif
#ifdef CAMERA_PERSPECTIVE
    const lane_mask seen = LANE_MASK(zc > c.sf / c.sc);
    const lane safe = LANE_SELECT((lane)(R(1)), zc, seen);
    const lane u = xc / safe * c.sc + c.sd;
    const lane v = -yc / safe * c.sc + c.se;
    const lane rad = LANE_SELECT((lane)(R(0)), c.sf / safe, seen);
#else
    const lane u = xc * c.sc + c.sd;
    const lane v = -yc * c.sc + c.se;
    const lane rad = (lane)(c.sf);
#endif
    const lane w = LANE_SELECT((lane)(R(0)), LANE_SELECT((lane)(R(-1)), rad, finite), alive);
    return pvec_of(u, v, zc, w);
}

/* The same for one particle (a straddling group's lanes, the tint pass). */
inline real4 camera_project_one(real4 p, camera_t c, int alive)
{
    const real dx = p.x - c.s0, dy = p.y - c.s1, dz = p.z - c.s2;
#ifdef CAMERA_XY
    const real xc = dx, yc = dy, zc = -dz;
    const int finite = isfinite(p.x) && isfinite(p.y);
#else
    const real xc = dx * c.s3 + dy * c.s4 + dz * c.s5;
    const real yc = dx * c.s6 + dy * c.s7 + dz * c.s8;
    const real zc = dx * c.s9 + dy * c.sa + dz * c.sb;
    const int finite = isfinite(p.x) && isfinite(p.y) && isfinite(p.z);
#endif
#ifdef CAMERA_PERSPECTIVE
    const int seen = zc > c.sf / c.sc;
    const real safe = seen ? zc : R(1);
    const real u = xc / safe * c.sc + c.sd;
    const real v = -yc / safe * c.sc + c.se;
    const real rad = seen ? c.sf / safe : R(0);
#else
    const real u = xc * c.sc + c.sd;
    const real v = -yc * c.sc + c.se;
    const real rad = c.sf;
#endif
    return (real4)(u, v, zc, alive ? (finite ? rad : R(-1)) : R(0));
}

#ifdef DEPTH_OF_FIELD
/* Screen records s of live lanes with their discs widened by the lens (see above);
 * records that are not discs (w <= 0) are kept as they are. */
inline pvec camera_defocus(pvec s, lens_t lens)
{
    const lane_mask drawn = LANE_MASK(s.w > R(0));
    const lane z = LANE_SELECT((lane)(R(1)), s.z, drawn);
    const lane blur = (lane)(lens.y) * fabs(s.z - (lane)(lens.x)) / z;
    const lane wide = sqrt(s.w * s.w + blur * blur);
    s.w = LANE_SELECT(s.w, wide, LANE_MASK((s.w > R(0)) & (blur > R(0))));
    return s;
}

inline real4 camera_defocus_one(real4 s, lens_t lens)
{
    if (!(s.w > R(0)))
        return s;
    const real blur = lens.y * fabs(s.z - lens.x) / s.z;
    if (blur > R(0))
        s.w = sqrt(s.w * s.w + blur * blur);
    return s;
}
#endif

#endif
