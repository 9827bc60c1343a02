/* normal: a push away from the force's point (the paper's figure 4;
 * particles/forces/normal.py), with the falloff F of every point force (forces.h):
 *
 *     a = strength * dir_away * F
 *
 * Evaluated as (r * s) * strength with s = F / d, s = 0 at d = 0 or outside the range:
 * the unit vector and the falloff share one division (FALLOFF_OVER), and with the
 * default sphere shape d is the |r| computed here, so the whole force is one square
 * root and one division (|r s| <= 1, so it overflows no sooner than the original's),
 * since this runs once per particle per force and is most of a memory-bound step's
 * arithmetic.
 */

inline pvec normal_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane s = FALLOFF_OVER(NORMAL, FALLOFF_DISTANCE(NORMAL, rx, ry, rz, len, f), len, f);
    return pscale(pvec_of(rx * s, ry * s, rz * s, (lane)(R(0))), f[F_STRENGTH]);
}
