/* Normal force: pushes away from a point, with falloff (the paper's figure 4):
 *
 *     a = strength * dir_away / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * When every normal force of the scene has the same small integer exponent the host
 * defines NORMAL_FALLOFF_POW=n and the power becomes n multiplications; otherwise powr.
 * Parameters, NORMAL_STRIDE reals per force:
 *     x, y, z, strength, falloff.strength, falloff.min, falloff.max, noise
 *
 * Evaluated as (r * s) * strength with s = 1 / (d (d + 1)^n), s = 0 at d = 0 or
 * outside the range: one square root and one division per force (the unit vector and
 * the falloff share the division; |r s| <= 1, so it overflows no sooner than the
 * original's), since this runs once per particle per force and is most of a
 * memory-bound step's arithmetic. Lanes outside the range divide 1 by 1, not by their
 * d (which may be 0), and are then set to 0: selects, not branches, so that the loop
 * over forces stays straight-line in every lane.
 */
#define NORMAL_STRIDE 8

/* (d + 1)^n for the compile-time exponent, unrolled here (a loop the compiler keeps
 * would serialise the multiplications of every particle). */
inline lane normal_falloff(lane x, __constant const real *f)
{
#ifdef NORMAL_FALLOFF_POW
    lane r = (lane)(R(1));
#pragma unroll
    for (int k = 0; k < NORMAL_FALLOFF_POW; ++k)
        r *= x;
    return r;
#else
    return powr(x, (lane)(f[4]));
#endif
}

inline pvec normal_accel(pvec p, __constant const real *f)
{
    const lane rx = p.x - f[0], ry = p.y - f[1], rz = p.z - f[2];
    const lane d = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane den = d * normal_falloff(d + R(1), f);
    const lane_mask inside = LANE_MASK((d >= f[5]) & (d <= f[6]) & (d > R(0)));
    const lane s = LANE_SELECT((lane)(R(0)), R(1) / LANE_SELECT((lane)(R(1)), den, inside), inside);
    return pscale(pvec_of(rx * s, ry * s, rz * s, (lane)(R(0))), f[3]);
}
