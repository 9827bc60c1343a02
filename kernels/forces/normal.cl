/* normal: a push away from the force's point, with falloff (the paper's figure 4;
 * particles/forces/normal.py):
 *
 *     a = strength * dir_away / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * When every normal force of the scene has the same small integer exponent the host
 * defines NORMAL_FALLOFF_POW=n and the power becomes n multiplications; otherwise powr.
 *
 * Evaluated as (r * s) * strength with s = 1 / (d (d + 1)^n), s = 0 at d = 0 or
 * outside the range: one square root and one division per force (the unit vector and
 * the falloff share the division; |r s| <= 1, so it overflows no sooner than the
 * original's), since this runs once per particle per force and is most of a
 * memory-bound step's arithmetic. Lanes outside the range divide 1 by 1, not by their
 * d (which may be 0), and are then set to 0: selects, not branches, so that the loop
 * over forces stays straight-line in every lane.
 */
#define NORMAL_FALLOFF (F_PARAMS + 0) /* falloff.strength */
#define NORMAL_MIN (F_PARAMS + 1)     /* falloff.min */
#define NORMAL_MAX (F_PARAMS + 2)     /* falloff.max */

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
    return powr(x, (lane)(f[NORMAL_FALLOFF]));
#endif
}

inline pvec normal_accel(pvec p, pvec v, __constant const real *f, real time,
                         uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane d = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane den = d * normal_falloff(d + R(1), f);
    const lane_mask inside = LANE_MASK((d >= f[NORMAL_MIN]) & (d <= f[NORMAL_MAX]) & (d > R(0)));
    const lane s = LANE_SELECT((lane)(R(0)), R(1) / LANE_SELECT((lane)(R(1)), den, inside), inside);
    return pscale(pvec_of(rx * s, ry * s, rz * s, (lane)(R(0))), f[F_STRENGTH]);
}
