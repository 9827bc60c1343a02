/* The preview rasteriser (the paper's preview: uniformly sized red dots): every drawn
 * particle marks the DOT x DOT pixels nearest its screen position (u, v) in a mask, one
 * uint per pixel; the host turns the mask into a red image. Cost: one work item per
 * particle and DOT^2 stores, whatever epsilon or the camera's depth.
 *
 * Marks are atomic ORs of 1: every writer writes the same bit, so the mask is the same
 * whatever the order, with no data race between particles sharing a pixel.
 *
 * It reads only the projection step's screen records (project.cl, camera.h): w > 0 a
 * particle to draw, w < 0 a live particle with a non-finite position (counted into
 * nonfinite), w = 0 nothing. DOT (pixels, >= 1) is structure, from the host.
 */
#include "common.h"

#pragma OPENCL FP_CONTRACT OFF

#ifndef DOT
#define DOT 2
#endif

__kernel void preview(__global const real4 *particle_screen,
                      const uint count,
                      const int w,
                      const int h,
                      __global uint *mask,
                      __global uint *nonfinite)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    const real4 sp = particle_screen[gid];
    if (!(sp.w > R(0))) {
        if (sp.w < R(0))
            atomic_inc(nonfinite);
        return;
    }
    /* The dot's first column and row: the DOT pixel centres nearest (u, v). The negated
     * range test rejects far particles (u or v overflowed) before any conversion. */
    const real c = sp.x - R(0.5) * (real)(DOT - 1);
    const real r = sp.y - R(0.5) * (real)(DOT - 1);
    if (!(c > R(-0.5) - (real)DOT && c < (real)w + R(0.5) && r > R(-0.5) - (real)DOT
          && r < (real)h + R(0.5)))
        return;
    const int c0 = (int)floor(c + R(0.5));
    const int r0 = (int)floor(r + R(0.5));
    for (int y = max(r0, 0); y < min(r0 + DOT, h); ++y)
        for (int x = max(c0, 0); x < min(c0 + DOT, w); ++x)
            atomic_or(&mask[(size_t)y * (size_t)w + (size_t)x], 1u);
}
