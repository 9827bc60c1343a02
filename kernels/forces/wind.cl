/* wind, as in the original program's wind kernel (particles/forces/wind.py): a push
 * along the vector given by the force's point, weakened by the falloff F of every point
 * force (forces.h), d measured from the particle to that point:
 *
 *     a = strength * point * F
 */

inline pvec wind_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane scale = FALLOFF_OVER(WIND, FALLOFF_DISTANCE(WIND, rx, ry, rz, len, f),
                                    (lane)(R(1)), f) * f[F_STRENGTH];
    return pvec_of(scale * f[F_X], scale * f[F_Y], scale * f[F_Z], (lane)(R(0)));
}
