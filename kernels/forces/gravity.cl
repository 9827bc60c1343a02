/* Gravity well at a fixed point.
 *
 * The paper's law (its published gravity kernel), softened by "+ 1":
 *     a = strength * G * mass * dir / (d + 1)^2
 * or, with "softening": {"law": "plummer", "epsilon": eps}, Plummer's softened
 * Newtonian gravity (Newtonian for eps = 0):
 *     a = strength * G * mass * r / (d^2 + eps^2)^(3/2)
 * d the distance to the well, r the vector toward it, dir = r / d. A particle exactly
 * on the well feels nothing under either law, never a NaN: lanes with nothing to
 * divide by divide by 1 and are then set to 0. When d^2 overflows, both laws give 0,
 * which is also the limit of the exact law.
 * Parameters, GRAVITY_STRIDE reals per force (packed by particles/forces.py):
 *     x, y, z, strength, mass, noise, plummer (0 or 1), eps^2
 */
#define GRAVITY_STRIDE 8

inline pvec gravity_accel(pvec p, __constant const real *f)
{
    const lane rx = f[0] - p.x, ry = f[1] - p.y, rz = f[2] - p.z;
    const real gm = f[3] * R(GRAVITATIONAL_CONSTANT) * f[4];
    const lane d2 = rx * rx + ry * ry + rz * rz;
    lane s;
    if (f[6] != R(0)) {
        const lane s2 = d2 + f[7];
        const lane_mask ok = LANE_MASK(s2 > R(0));
        s = LANE_SELECT((lane)(R(0)), gm / LANE_SELECT((lane)(R(1)), s2 * LANE_SQRT(s2), ok), ok);
    } else {
        const lane d = LANE_SQRT(d2);
        const lane d1 = d + R(1);
        const lane_mask ok = LANE_MASK(d > R(0));
        const lane inv_d = R(1) / LANE_SELECT((lane)(R(1)), d, ok);
        s = LANE_SELECT((lane)(R(0)), inv_d * (gm / (d1 * d1)), ok);
    }
    return pvec_of(rx * s, ry * s, rz * s, (lane)(R(0)));
}
