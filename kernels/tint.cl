/* The tint pass of the render pipeline (particles/render/look.py has the formula and its
 * NumPy reference): every drawn slot's weights, one per channel, into particle_tint,
 * read by the rasterisers after the projection step.
 *
 *     tint = emitter colour * ramp(attribute) * fade, each channel clamped to [0, 1]
 *
 * Structure from the host: TINT_CHANNELS (1 or 3), PARTICLE_COLORS (particle_color:
 * rgb of the particle's emitter, w its index, -1 for initial particles), EMITTER_COLORS
 * (the rgb is used), PARTICLE_BIRTHS (particle_birth: birth time in frames),
 * COLOR_BY_AGE / _SPEED / _DEPTH / _EMITTER (the ramp's attribute), VELOCITY_FROM_PREV
 * (speed from position Verlet's previous position), FADE_IN, FADE_OUT. The numbers are
 * `look` (LOOK_HEADER reals then the stops): range low, 1 / span, the number of stops,
 * fade in, fade out; stops are (position, r, g, b), positions increasing.
 *
 * One slot per work item (a slot whose screen record is not a disc gets weight 0).
 *
 * MOTION_BLUR: the screen buffer holds every sample's records (project.cl's
 * screen_offset), and the host runs this once per sample, from screen_offset in both it
 * and particle_tint, so that one rasterisation takes all the samples with their weights.
 * Per sample, not once for all: a depth ramp reads the sample's own record. Slot i of a
 * sample is particle i (its colour, birth, death and velocity are the frame's own). The
 * stores are one real4 each, not lanes.h's grouped ones, so an offset of sample * count
 * records, not a multiple of any group, is safe as it is.
 */
#include "common.h"
#include "look.h"

#define LOOK_LO 0
#define LOOK_INV_SPAN 1
#define LOOK_STOPS 2
#define LOOK_FADE_IN 3
#define LOOK_FADE_OUT 4


#if defined(COLOR_BY_AGE) || defined(COLOR_BY_SPEED) || defined(COLOR_BY_DEPTH) || \
    defined(COLOR_BY_EMITTER)
#define HAS_RAMP 1
#endif

/* The ramp's colour at t in [0, 1]: linear between stops, held past the ends. */
inline real4 ramp_at(__global const real *look, real t)
{
    const int n = (int)look[LOOK_STOPS];
    __global const real *stop = look + LOOK_HEADER;
    if (t <= stop[0])
        return (real4)(stop[1], stop[2], stop[3], R(0));
    for (int k = 1; k < n; ++k) {
        __global const real *b = stop + 4 * k;
        if (t <= b[0]) {
            __global const real *a = b - 4;
            const real span = b[0] - a[0];
            const real w = span > R(0) ? (t - a[0]) / span : R(1);
            return (real4)(a[1] + (b[1] - a[1]) * w, a[2] + (b[2] - a[2]) * w,
                           a[3] + (b[3] - a[3]) * w, R(0));
        }
    }
    __global const real *last = stop + 4 * (n - 1);
    return (real4)(last[1], last[2], last[3], R(0));
}


__kernel void tint(__global const real4 *particle_pos,
                   __global const real4 *particle_motion,
                   __global const int *particle_death,
                   __global const real4 *particle_color,
                   __global const real *particle_birth,
                   __global real4 *particle_screen,
                   const uint count,
                   const real now,
                   const real inv_dt_prev,
                   __global const real *look,
                   __global real4 *particle_tint
#ifdef MOTION_BLUR
                   , const uint screen_offset
#endif
#ifdef LOOK_DEFOCUS
                   , const real2 lens
#endif
#ifdef LIGHTS
                   , __global const real4 *particle_light
#endif
                   )
{
#ifdef MOTION_BLUR
    particle_screen += screen_offset;
    particle_tint += screen_offset;
#endif
    const uint i = get_global_id(0);
    if (i >= count)
        return;
    const real4 sp = particle_screen[i];
    if (!(sp.w > R(0))) {
        /* Written all the same: the splat's locate reads every slot's tint. */
        particle_tint[i] = (real4)(R(0));
        return;
    }
    real4 rgb = (real4)(R(1), R(1), R(1), R(0));
#ifdef PARTICLE_LOOKS
    const particle_look_t pl = particle_look(look, particle_color[i], PARTICLE_DEATH(i),
                                             particle_birth[i], now);
    rgb = pl.rgb;
    const real size = pl.size, intensity = pl.intensity;
    const int over = pl.over;
#ifdef LIGHTS
    if (over) {
        /* Lit: the light that reaches it (light.cl), times its own colour. */
        const real4 lit = particle_light[i];
        rgb = (real4)(rgb.x * lit.x, rgb.y * lit.y, rgb.z * lit.z, R(0));
    }
#endif
    real lens_light = R(1);
#ifdef LOOK_SIZES
    {
        /* The disc at its own size, then (LOOK_DEFOCUS) widened by the thin lens as
         * camera.h's camera_defocus widens a pinhole disc, its light weighed by
         * (r / r_new)^2 so that it keeps its total. */
        real r = sp.w * (size * look[LOOK_INV_EPSILON]);
#ifdef LOOK_DEFOCUS
        const real blur = lens.y * fabs(sp.z - lens.x) / sp.z;
        if (blur > R(0)) {
            const real wide = sqrt(r * r + blur * blur);
            const real ratio = r / wide;
            lens_light = ratio * ratio;
            r = wide;
        }
#endif
        particle_screen[i].w = r;
    }
#endif
#endif
#ifdef EMITTER_COLORS
    rgb = particle_color[i];
#endif
#ifdef PARTICLE_BIRTHS
    const real age = now - particle_birth[i];
#endif
#ifdef HAS_RAMP
#if defined(COLOR_BY_AGE)
    const real x = age;
#elif defined(COLOR_BY_SPEED)
    const real4 p = particle_pos[i], m = particle_motion[i];
#ifdef VELOCITY_FROM_PREV
    const real4 v = (p - m) * inv_dt_prev;
#else
    const real4 v = m;
#endif
    const real x = sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
#elif defined(COLOR_BY_DEPTH)
    const real x = sp.z;
#else
    const real x = particle_color[i].w;
#endif
    const real t = clamp((x - look[LOOK_LO]) * look[LOOK_INV_SPAN], R(0), R(1));
    const real4 ramp = ramp_at(look, t);
    rgb = (real4)(rgb.x * ramp.x, rgb.y * ramp.y, rgb.z * ramp.z, R(0));
#endif
    real fade = R(1);
#ifdef PARTICLE_LOOKS
    {
        const real alpha = pl.opacity * pl.fade;
        const real sized = look[LOOK_PEAK_SIZED] > R(0)
                           ? (over ? look[LOOK_INV_EPSILON] : size * look[LOOK_INV_EPSILON])
                           : R(1);
        const real k = intensity * alpha * sized * lens_light * look[LOOK_INV_LIGHT];
#if TINT_CHANNELS == 1
        const real a = over ? alpha * lens_light : R(0);
        particle_tint[i] = (real4)(clamp(k, R(0), R(1)), R(0), R(0), a);
#else
        const real a = over ? alpha * lens_light : R(0);
        particle_tint[i] = (real4)(clamp(rgb.x * k, R(0), R(1)), clamp(rgb.y * k, R(0), R(1)),
                                   clamp(rgb.z * k, R(0), R(1)), a);
#endif
    }
    return;
#endif
#ifdef FADE_IN
    fade *= clamp(age / look[LOOK_FADE_IN], R(0), R(1));
#endif
#if defined(FADE_OUT) && defined(HAS_LIFETIME)
    const int death = particle_death[i];
    if (death >= 0)
        fade *= clamp(((real)death + R(1) - now) / look[LOOK_FADE_OUT], R(0), R(1));
#endif
#if TINT_CHANNELS == 1
    particle_tint[i] = (real4)(clamp(fade, R(0), R(1)), R(0), R(0), R(0));
#else
    particle_tint[i] = (real4)(clamp(rgb.x * fade, R(0), R(1)), clamp(rgb.y * fade, R(0), R(1)),
                               clamp(rgb.z * fade, R(0), R(1)), R(0));
#endif
}
