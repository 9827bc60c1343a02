/* Colliders (particles/colliders.py has the same contacts and responses in NumPy).
 *
 * Every integrator ends its step with COLLIDE(p0, p1, v): p0 where the particle was, p1
 * where the step took it, v its velocity after the step. Each of the scene's colliders
 * (COLLIDERS of them; per collider i the host defines COLLIDER_SHAPE_i: 0 plane,
 * 1 sphere, 2 box; COLLIDER_INSIDE_i; COLLIDER_ACTION_i: 0 bounce, 1 stick, 2 kill) tests
 * the segment p0 -> p1, not only its end, so no particle ends a step on the wrong side
 * whatever its speed:
 *   - where the segment first reaches the wrong side, the contact c and the surface's
 *     normal n (towards the allowed side); a segment that starts on the wrong side (a
 *     newborn inside a ball) contacts where its end is pushed out to;
 *   - bounce: the rest of the path beyond c, its normal part reflected and scaled by
 *     `bounce` and its tangential part by 1 - `friction`; the velocity likewise (where
 *     it points into the surface); stick: c and velocity 0; kill: the particle dies here
 *     (its slot is freed: COLLIDER_KILLS, see kill_lanes);
 *   - then, for curved surfaces, an end the tangential path took back in is pushed out.
 * Contacts and pushes land MARGIN epsilons (of the coordinates' size) on the allowed side,
 * so that rounding never leaves a particle on the wrong one. An inside box is its six
 * faces, as planes, in turn (a corner reflects off two).
 *
 * A collider's numbers are a record of COLLIDER_RECORD reals from COLLIDER_PARAMS in
 * force_params: plane point, unit normal; sphere centre, radius; box min, max; then
 * bounce and friction at 8 and 9. Work on LANES particles at once (lanes.h).
 */
#ifndef PARTICLES_COLLIDERS_H
#define PARTICLES_COLLIDERS_H

#include "lanes.h"

#define COLLIDER_RECORD 12
#define COLLIDER_BOUNCE 8
#define COLLIDER_FRICTION 9
#define COLLIDER_MARGIN R(16)

inline lane pdot(pvec a, pvec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline pvec pconst(real x, real y, real z) { return pvec_of(x, y, z, R(0)); }
inline lane lane_abs(lane x) { return LANE_SELECT(x, -x, x < R(0)); }
inline lane lane_max(lane a, lane b) { return LANE_SELECT(a, b, b > a); }

/* How far past a surface a point at p is put: MARGIN epsilons of its coordinates' size. */
inline lane collider_margin(pvec p)
{
    return COLLIDER_MARGIN * REAL_EPSILON *
           (lane_max(lane_max(lane_abs(p.x), lane_abs(p.y)), lane_abs(p.z)) + R(1));
}

/* The response at contact c, normal n, for lanes `hit`; returns the lanes it moved. */
inline lane_mask collider_respond(lane_mask hit, pvec c, pvec n, pvec *p1, pvec *v,
                                  real bounce, real friction, const int action,
                                  lane_mask *killed)
{
    c = padd(c, pscale(n, collider_margin(c)));
    if (action == 2) {
        *killed |= hit;
        *p1 = pselect(*p1, c, hit);
        return hit;
    }
    if (action == 1) {
        *p1 = pselect(*p1, c, hit);
        *v = pselect(*v, pzero(), hit);
        return hit;
    }
    const pvec rest = psub(*p1, c);
    const lane rn = pdot(rest, n);
    const pvec tangent = psub(rest, pscale(n, rn));
    const pvec end = psub(padd(c, pscale(tangent, R(1) - friction)), pscale(n, rn * bounce));
    const lane vn = pdot(*v, n);
    const pvec vt = psub(*v, pscale(n, vn));
    const pvec bounced = psub(pscale(vt, R(1) - friction), pscale(n, vn * bounce));
    *p1 = pselect(*p1, end, hit);
    *v = pselect(*v, bounced, hit & LANE_MASK(vn < R(0)));
    return hit;
}

/* -- planes: point P, unit normal N --------------------------------------------------- */

inline lane_mask collide_plane(pvec p0, pvec *p1, pvec *v, lane_mask active,
                               real px, real py, real pz, real nx, real ny, real nz,
                               real bounce, real friction, const int action, lane_mask *killed)
{
    const pvec n = pconst(nx, ny, nz);
    const pvec point = pconst(px, py, pz);
    const lane s0 = pdot(psub(p0, point), n);
    const lane s1 = pdot(psub(*p1, point), n);
    const lane_mask hit = active & LANE_MASK(s1 < R(0));
    if (!lanes_any(hit))  /* most steps of most particles: nothing else to do */
        return hit;
    const lane_mask crossing = LANE_MASK(s0 > R(0));
    const lane t = s0 / LANE_SELECT((lane)(R(1)), s0 - s1, crossing & hit);
    const pvec crossed = padd(p0, pscale(psub(*p1, p0), LANE_SELECT((lane)(R(0)), t, crossing)));
    const pvec pushed = psub(*p1, pscale(n, s1));
    const pvec c = pselect(pushed, crossed, crossing);
    lane_mask moved = collider_respond(hit, c, n, p1, v, bounce, friction, action, killed);
    /* The end on the wrong side after all (rounding of a grazing path): onto the plane. */
    const lane s2 = pdot(psub(*p1, point), n);
    const lane_mask again = active & LANE_MASK(s2 < R(0));
    *p1 = pselect(*p1, padd(*p1, pscale(n, collider_margin(*p1) - s2)), again);
    return moved | again;
}

/* -- spheres: centre C, radius r; particles stay outside (inside = 0) or inside -------- */

inline lane_mask collide_sphere(pvec p0, pvec *p1, pvec *v, lane_mask active,
                                real cx, real cy, real cz, real r, const int inside,
                                real bounce, real friction, const int action, lane_mask *killed)
{
    const pvec centre = pconst(cx, cy, cz);
    const pvec away = psub(*p1, centre);
    const lane dist2 = pdot(away, away);
    const pvec d = psub(*p1, p0);
    const pvec m = psub(p0, centre);
    const lane a = pdot(d, d);
    const lane b = pdot(m, d);
    const lane cc = pdot(m, m) - r * r;
    lane_mask hit;
    if (inside) {
        /* The ball is convex: a path whose end is inside never left it. */
        hit = active & LANE_MASK(dist2 > r * r);
    } else {
        /* An end inside, or a path through the ball with both ends outside (a fast
         * particle): its nearest point to the centre lies within the step and inside
         * the ball, i.e. 0 < -b/a < 1 and cc - b^2/a < 0 (no division needed). */
        const lane_mask through = LANE_MASK((cc > R(0)) & (b < R(0)) & (b > -a) &
                                            (a * cc < b * b));
        hit = active & (LANE_MASK(dist2 < r * r) | through);
    }
    if (!lanes_any(hit))  /* most steps of most particles: nothing else to do */
        return hit;
    const lane disc = lane_max(b * b - a * cc, (lane)(R(0)));
    lane_mask started_right;
    lane root;
    if (inside) {
        started_right = LANE_MASK(cc < R(0));
        root = -b + LANE_SQRT(disc);
    } else {
        started_right = LANE_MASK(cc > R(0));
        root = -b - LANE_SQRT(disc);
    }
    const lane_mask moving = LANE_MASK(a > R(0));
    lane t = root / LANE_SELECT((lane)(R(1)), a, moving);
    t = LANE_SELECT((lane)(R(0)), t, moving);
    t = LANE_SELECT(t, (lane)(R(0)), t < R(0));
    t = LANE_SELECT(t, (lane)(R(1)), t > R(1));
    const pvec crossed = padd(p0, pscale(d, t));
    const lane dist = LANE_SQRT(dist2);
    const lane_mask has_dir = LANE_MASK(dist > R(0));
    const pvec unit_away = pselect(pconst(R(0), R(1), R(0)),
                                   pscale(away, R(1) / LANE_SELECT((lane)(R(1)), dist, has_dir)),
                                   has_dir);
    const pvec projected = padd(centre, pscale(unit_away, (lane)(r)));
    const pvec c = pselect(projected, crossed, started_right);
    const pvec out = psub(c, centre);
    const lane out_len = LANE_SQRT(pdot(out, out));
    const lane_mask has_out = LANE_MASK(out_len > R(0));
    pvec n = pselect(pconst(R(0), R(1), R(0)),
                     pscale(out, R(1) / LANE_SELECT((lane)(R(1)), out_len, has_out)), has_out);
    if (inside)
        n = pscale(n, (lane)(R(-1)));
    lane_mask moved = collider_respond(hit, c, n, p1, v, bounce, friction, action, killed);
    /* The tangential path of a bounce can re-enter a ball (or leave one it lives in):
     * then the end goes to the surface, radially. */
    const pvec away2 = psub(*p1, centre);
    const lane dist2b = pdot(away2, away2);
    const lane_mask again = active & LANE_MASK(inside ? (dist2b > r * r) : (dist2b < r * r));
    const lane len2 = LANE_SQRT(dist2b);
    const lane_mask has2 = LANE_MASK(len2 > R(0));
    const pvec unit2 = pselect(pconst(R(0), R(1), R(0)),
                               pscale(away2, R(1) / LANE_SELECT((lane)(R(1)), len2, has2)), has2);
    const pvec surface = padd(centre, pscale(unit2, (lane)(r)));
    const lane push = inside ? -collider_margin(surface) : collider_margin(surface);
    *p1 = pselect(*p1, padd(surface, pscale(unit2, push)), again);
    return moved | again;
}

/* -- boxes: min lo, max hi ------------------------------------------------------------ */

/* Outside a box (particles stay out): the slab test for where the path enters. */
inline lane_mask collide_box_outside(pvec p0, pvec *p1, pvec *v, lane_mask active,
                                     real lx, real ly, real lz, real hx, real hy, real hz,
                                     real bounce, real friction, const int action,
                                     lane_mask *killed)
{
    const pvec e = *p1;
    const lane_mask end_in = LANE_MASK((e.x > lx) & (e.x < hx) & (e.y > ly) &
                                       (e.y < hy) & (e.z > lz) & (e.z < hz));
    /* Cheap first: lanes whose path's bounding box meets the box at all. */
    const lane_mask near = LANE_MASK((fmin(p0.x, e.x) < hx) & (fmax(p0.x, e.x) > lx) &
                                     (fmin(p0.y, e.y) < hy) & (fmax(p0.y, e.y) > ly) &
                                     (fmin(p0.z, e.z) < hz) & (fmax(p0.z, e.z) > lz));
    if (!lanes_any(active & near))
        return active & end_in;
    const pvec d = psub(e, p0);
    const lane inf = (lane)(R(INFINITY));
    /* Per axis, where the path enters and leaves the slab; a path along an axis (d 0) is
     * within that slab for ever (-inf, inf) or never (inf, -inf). */
#define SAFE(c) LANE_SELECT((lane)(R(1)), d.c, d.c != R(0))
#define WITHIN(c, lo, hi) ((p0.c > lo) & (p0.c < hi))
#define SLAB_IN(c, lo, hi) LANE_SELECT(LANE_SELECT(inf, -inf, WITHIN(c, lo, hi)),          \
        LANE_SELECT((hi - p0.c) / SAFE(c), (lo - p0.c) / SAFE(c), d.c > R(0)), d.c != R(0))
#define SLAB_OUT(c, lo, hi) LANE_SELECT(LANE_SELECT(-inf, inf, WITHIN(c, lo, hi)),         \
        LANE_SELECT((lo - p0.c) / SAFE(c), (hi - p0.c) / SAFE(c), d.c > R(0)), d.c != R(0))
    const lane tx = SLAB_IN(x, lx, hx), ty = SLAB_IN(y, ly, hy), tz = SLAB_IN(z, lz, hz);
    const lane t_out = fmin(fmin(SLAB_OUT(x, lx, hx), SLAB_OUT(y, ly, hy)),
                            SLAB_OUT(z, lz, hz));
#undef SLAB_IN
#undef SLAB_OUT
#undef WITHIN
#undef SAFE
    const lane t_in = fmax(fmax(tx, ty), tz);
    /* A path through the box with both ends outside (a fast particle). */
    const lane_mask through = LANE_MASK((t_in >= R(0)) & (t_in < R(1)) & (t_in < t_out));
    const lane_mask hit = active & (end_in | through);
    if (!lanes_any(hit))
        return hit;
    const lane_mask use_x = LANE_MASK((tx >= ty) & (tx >= tz));
    const lane_mask use_y = LANE_MASK((ty > tx) & (ty >= tz));
    lane t = LANE_SELECT(LANE_SELECT(tz, ty, use_y), tx, use_x);
    t = LANE_SELECT(t, (lane)(R(0)), t < R(0));
    t = LANE_SELECT(t, (lane)(R(1)), t > R(1));
    const pvec entry = padd(p0, pscale(d, t));
    const lane sx = LANE_SELECT((lane)(R(1)), (lane)(R(-1)), d.x > R(0));
    const lane sy = LANE_SELECT((lane)(R(1)), (lane)(R(-1)), d.y > R(0));
    const lane sz = LANE_SELECT((lane)(R(1)), (lane)(R(-1)), d.z > R(0));
    const lane zero = (lane)(R(0));
    const pvec n_entry = pvec_of(LANE_SELECT(zero, sx, use_x),
                                 LANE_SELECT(zero, sy, use_y & lane_not(use_x)),
                                 LANE_SELECT(sz, zero, use_x | use_y), zero);
    /* A path that starts inside leaves through the face nearest its end. */
    const lane_mask started_in = LANE_MASK((p0.x > lx) & (p0.x < hx) & (p0.y > ly) &
                                           (p0.y < hy) & (p0.z > lz) & (p0.z < hz));
    const lane dxl = e.x - lx, dxh = hx - e.x, dyl = e.y - ly, dyh = hy - e.y,
               dzl = e.z - lz, dzh = hz - e.z;
    const lane bx = LANE_SELECT(dxh, dxl, dxl < dxh), by = LANE_SELECT(dyh, dyl, dyl < dyh),
               bz = LANE_SELECT(dzh, dzl, dzl < dzh);
    const lane_mask out_x = LANE_MASK((bx <= by) & (bx <= bz));
    const lane_mask out_y = LANE_MASK((by < bx) & (by <= bz));
    const lane_mask out_z = lane_not(out_x | out_y);
    const pvec exit_point = pvec_of(
        LANE_SELECT(e.x, LANE_SELECT((lane)(hx), (lane)(lx), dxl < dxh), out_x),
        LANE_SELECT(e.y, LANE_SELECT((lane)(hy), (lane)(ly), dyl < dyh), out_y),
        LANE_SELECT(e.z, LANE_SELECT((lane)(hz), (lane)(lz), dzl < dzh), out_z), e.w);
    const pvec n_exit = pvec_of(
        LANE_SELECT(zero, LANE_SELECT((lane)(R(1)), (lane)(R(-1)), dxl < dxh), out_x),
        LANE_SELECT(zero, LANE_SELECT((lane)(R(1)), (lane)(R(-1)), dyl < dyh), out_y),
        LANE_SELECT(zero, LANE_SELECT((lane)(R(1)), (lane)(R(-1)), dzl < dzh), out_z), zero);
    const pvec c = pselect(entry, exit_point, started_in);
    const pvec n = pselect(n_entry, n_exit, started_in);
    return collider_respond(hit, c, n, p1, v, bounce, friction, action, killed);
}

/* An inside box's last word: every coordinate within [min, max], MARGIN inside. */
inline lane_mask clamp_into_box(pvec *p1, lane_mask active, real lx, real ly, real lz,
                                real hx, real hy, real hz)
{
    const pvec e = *p1;
    const lane m = collider_margin(e);
    const lane_mask out = active & LANE_MASK((e.x < lx) | (e.x > hx) | (e.y < ly) |
                                             (e.y > hy) | (e.z < lz) | (e.z > hz));
#define CLAMP_C(c, lo, hi) LANE_SELECT(LANE_SELECT(e.c, lo + m, e.c < lo), hi - m, e.c > hi)
    const pvec inside = pvec_of(CLAMP_C(x, lx, hx), CLAMP_C(y, ly, hy), CLAMP_C(z, lz, hz), e.w);
#undef CLAMP_C
    *p1 = pselect(e, inside, out);
    return out;
}

/* -- one collider, by its structure defines ------------------------------------------- */

#define CP(i, k) force_params[COLLIDER_PARAMS + (i) * COLLIDER_RECORD + (k)]

/* The lanes collider i acts on: with emitter groups, those whose particle's bit is in
 * its mask COLLIDER_GROUP_i (forces.h's group_has). */
#ifdef GROUPS
#define COLLIDER_ACTIVE(i) (active_all & group_has(COLLIDER_GROUP_##i, group))
#else
#define COLLIDER_ACTIVE(i) active_all
#endif

#define COLLIDE_ONE(i)                                                                     \
    do {                                                                                   \
        const lane_mask active = COLLIDER_ACTIVE(i);                                       \
        const real bounce_ = CP(i, COLLIDER_BOUNCE), friction_ = CP(i, COLLIDER_FRICTION); \
        if (COLLIDER_SHAPE_##i == 0) {                                                     \
            touched |= collide_plane(p0, p1, v, active, CP(i, 0), CP(i, 1), CP(i, 2),      \
                                     CP(i, 3), CP(i, 4), CP(i, 5), bounce_, friction_,     \
                                     COLLIDER_ACTION_##i, killed);                         \
        } else if (COLLIDER_SHAPE_##i == 1) {                                              \
            touched |= collide_sphere(p0, p1, v, active, CP(i, 0), CP(i, 1), CP(i, 2),     \
                                      CP(i, 3), COLLIDER_INSIDE_##i, bounce_, friction_,   \
                                      COLLIDER_ACTION_##i, killed);                        \
        } else if (COLLIDER_INSIDE_##i) {                                                  \
            /* Inside a box: its six faces as planes, in turn. */                          \
            for (int axis_ = 0; axis_ < 3; ++axis_) {                                      \
                const real nx_ = axis_ == 0 ? R(1) : R(0), ny_ = axis_ == 1 ? R(1) : R(0), \
                           nz_ = axis_ == 2 ? R(1) : R(0);                                 \
                touched |= collide_plane(p0, p1, v, active, CP(i, 0), CP(i, 1), CP(i, 2),  \
                                         nx_, ny_, nz_, bounce_, friction_,                \
                                         COLLIDER_ACTION_##i, killed);                     \
                touched |= collide_plane(p0, p1, v, active, CP(i, 3), CP(i, 4), CP(i, 5),  \
                                         -nx_, -ny_, -nz_, bounce_, friction_,             \
                                         COLLIDER_ACTION_##i, killed);                     \
            }                                                                              \
            /* A path bounced off one face can overshoot the opposite one (it crosses     \
             * the box in less than a step): then it stays at that face. */               \
            touched |= clamp_into_box(p1, active, CP(i, 0), CP(i, 1), CP(i, 2), CP(i, 3),  \
                                      CP(i, 4), CP(i, 5));                                 \
        } else {                                                                           \
            touched |= collide_box_outside(p0, p1, v, active, CP(i, 0), CP(i, 1), CP(i, 2), \
                                           CP(i, 3), CP(i, 4), CP(i, 5), bounce_,          \
                                           friction_, COLLIDER_ACTION_##i, killed);        \
        }                                                                                  \
    } while (0)

/* Every collider of the scene on this work item's paths p0 -> *p1 (lanes `active`);
 * returns the lanes any collider moved; *killed gets the lanes a kill collider took. */
inline lane_mask collide_all(pvec p0, pvec *p1, pvec *v, lane_mask active_all,
                             lane_mask *killed, __constant const real *force_params
                             GROUP_PARAM)
{
    lane_mask touched = (lane_mask)(0);
#if COLLIDERS > 0
    COLLIDE_ONE(0);
#endif
#if COLLIDERS > 1
    COLLIDE_ONE(1);
#endif
#if COLLIDERS > 2
    COLLIDE_ONE(2);
#endif
#if COLLIDERS > 3
    COLLIDE_ONE(3);
#endif
#if COLLIDERS > 4
    COLLIDE_ONE(4);
#endif
#if COLLIDERS > 5
    COLLIDE_ONE(5);
#endif
#if COLLIDERS > 6
    COLLIDE_ONE(6);
#endif
#if COLLIDERS > 7
    COLLIDE_ONE(7);
#endif
#if COLLIDERS > 8
#error "at most 8 colliders (particles.colliders.MAX_COLLIDERS)"
#endif
    return touched;
}

/* Kill colliders: each killed lane's slot dies at this frame (particle_death) and goes on
 * the frame's kill list (kill_count counts, kill_list holds the slots), which the host
 * reads back to free the slots. Rare: lane by lane. */
inline void kill_lanes(lane_mask killed, uint base, uint count, int frame,
                       __global int *particle_death, __global uint *kill_count,
                       __global uint *kill_list)
{
#ifdef COLLIDER_KILLS
    if (!lanes_any(killed))
        return;
    int flags[LANES];
    lanes_to_ints(killed, flags);
    for (int k = 0; k < LANES; ++k) {
        const uint i = base + (uint)k;
        if (flags[k] && i < count) {
            particle_death[i] = frame;
            kill_list[atomic_inc(kill_count)] = i;
        }
    }
#endif
}

#endif
