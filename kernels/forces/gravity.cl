/* gravity: a well at the force's point (particles/forces/gravity.py).
 *
 * The paper's law (its published gravity kernel), softened by "+ 1":
 *     a = strength * G * mass * dir / (d + 1)^2
 * or, with "softening": {"law": "plummer", "epsilon": eps}, Plummer's softened
 * Newtonian gravity (Newtonian for eps = 0):
 *     a = strength * G * mass * r / (d^2 + eps^2)^(3/2)
 * d the distance to the well, r the vector toward it, dir = r / d, times the falloff F
 * every point force has (forces.h; 1 by default). A particle exactly on the well feels
 * nothing under either law, never a NaN: lanes with nothing to divide by divide by 1
 * and are then set to 0. When d^2 overflows, both laws give 0, which is also the limit
 * of the exact law.
 */
#define GRAVITY_GM (F_PARAMS + 0)      /* G * mass */
#define GRAVITY_PLUMMER (F_PARAMS + 1) /* 1 for the plummer law, else 0 */
#define GRAVITY_EPS2 (F_PARAMS + 2)    /* eps^2 */

inline pvec gravity_accel(pvec p, pvec v, __constant const real *f, real time,
                          uint seed)
{
    const lane rx = f[F_X] - p.x, ry = f[F_Y] - p.y, rz = f[F_Z] - p.z;
    const real gm = f[F_STRENGTH] * f[GRAVITY_GM];
    const lane d2 = rx * rx + ry * ry + rz * rz;
    lane s;
    if (f[GRAVITY_PLUMMER] != R(0)) {
        const lane s2 = d2 + f[GRAVITY_EPS2];
        const lane_mask ok = LANE_MASK(s2 > R(0));
        s = LANE_SELECT((lane)(R(0)), gm / LANE_SELECT((lane)(R(1)), s2 * LANE_SQRT(s2), ok), ok);
    } else {
        const lane d = LANE_SQRT(d2);
        const lane d1 = d + R(1);
        const lane_mask ok = LANE_MASK(d > R(0));
        const lane inv_d = R(1) / LANE_SELECT((lane)(R(1)), d, ok);
        s = LANE_SELECT((lane)(R(0)), inv_d * (gm / (d1 * d1)), ok);
    }
    /* The falloff's distances do not depend on r's sign (r points toward the well). */
    s *= FALLOFF_OVER(GRAVITY, FALLOFF_DISTANCE(GRAVITY, rx, ry, rz, LANE_SQRT(d2), f),
                      (lane)(R(1)), f);
    return pvec_of(rx * s, ry * s, rz * s, (lane)(R(0)));
}
