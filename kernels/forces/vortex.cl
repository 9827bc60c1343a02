/* vortex: a swirl around the axis through the force's point (particles/forces/vortex.py):
 *
 *     r_perp = r - (r . a) a,   a = strength * (a x r_perp) / |r_perp| * F
 *
 * a x r_perp = a x r (a x a = 0), so the cross product takes r itself; the falloff F
 * (forces.h) shares the division by |r_perp|, which also leaves 0 on the axis. On it, r_perp
 * is rounding (its direction is noise): below 8 epsilon of |r| it counts as 0 (compared
 * squared, so that the default falloff costs one square root in all).
 */

inline pvec vortex_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const real ax = f[F_AX], ay = f[F_AY], az = f[F_AZ];
    const lane along = rx * ax + ry * ay + rz * az;
    const lane qx = rx - along * ax, qy = ry - along * ay, qz = rz - along * az;
    const lane len2 = rx * rx + ry * ry + rz * rz;
    const lane q2 = qx * qx + qy * qy + qz * qz;
    const real tiny = R(8) * REAL_EPSILON;
    const lane_mask off_axis = LANE_MASK(q2 > (tiny * tiny) * len2);
    lane s;
    if (FALLOFF_PLAIN(VORTEX)) {
        /* One square root and one division: F / |r_perp|, 0 on the axis. */
        const lane q = LANE_SQRT(q2);
        s = LANE_SELECT((lane)(R(0)),
                        falloff_range2(len2, f) / LANE_SELECT((lane)(R(1)), q, off_axis),
                        off_axis);
    } else {
        const lane len = LANE_SQRT(len2);
        const lane perp = LANE_SELECT((lane)(R(0)), LANE_SQRT(q2), off_axis);
        s = FALLOFF_OVER(VORTEX, FALLOFF_DISTANCE(VORTEX, rx, ry, rz, len, f), perp, f);
    }
    s *= f[F_STRENGTH];
    return pvec_of((ay * rz - az * ry) * s, (az * rx - ax * rz) * s, (ax * ry - ay * rx) * s,
                   (lane)(R(0)));
}
