/* wind, as in the original program's wind kernel (particles/forces/wind.py): a push
 * along the vector given by the force's point, weakened by the distance to that point:
 *
 *     a = strength * point / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 */
#define WIND_FALLOFF (F_PARAMS + 0) /* falloff.strength */
#define WIND_MIN (F_PARAMS + 1)     /* falloff.min */
#define WIND_MAX (F_PARAMS + 2)     /* falloff.max */

inline pvec wind_accel(pvec p, pvec v, __constant const real *f, real time,
                       uint seed)
{
    const lane dx = f[F_X] - p.x, dy = f[F_Y] - p.y, dz = f[F_Z] - p.z;
    const lane d = LANE_SQRT(dx * dx + dy * dy + dz * dz);
#ifdef WIND_FALLOFF_POW
    lane fall = (lane)(R(1));
#pragma unroll
    for (int k = 0; k < WIND_FALLOFF_POW; ++k)
        fall *= d + R(1);
#else
    const lane fall = powr(d + R(1), (lane)(f[WIND_FALLOFF]));
#endif
    /* d + 1 >= 1, so the division is safe; lanes outside the range get 0. */
    const lane scale = LANE_SELECT((lane)(R(0)), f[F_STRENGTH] / fall,
                                   LANE_MASK((d >= f[WIND_MIN]) & (d <= f[WIND_MAX])));
    return pvec_of(scale * f[F_X], scale * f[F_Y], scale * f[F_Z], (lane)(R(0)));
}
