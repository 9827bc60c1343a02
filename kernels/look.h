/* An emitter's look evaluated for one particle (particles/look.py: look_table has the
 * layout, looks_reference the same arithmetic in NumPy): shared by the tint pass
 * (tint.cl) and the lights' shadow passes (light.cl), so both see one size and one
 * opacity per particle.
 *
 * PARTICLE_LOOKS (emitters with a `look`): a record of LOOK_RECORD reals per group from TABLE_START (group 0 the initial particles, group
 * k + 1 emitter k's: particle_color.w + 1), then the curves over life sampled at
 * LIFE_SAMPLES ages. A record: size, opacity, intensity, r, g, b, the size draw's
 * range lo, hi, fade in, fade out, over (1: composited over), then the offsets of the
 * size, opacity, intensity and colour tables (-1: the record's number). Per particle,
 * with its normalised age a = (now - birth) / (death - birth) in [0, 1] (0 for one that
 * never dies) and u = particle_color.x its size draw in [0, 1):
 *
 *     size   = size(a) * (lo + (hi - lo) * u)
 *     alpha  = opacity(a) * fade                     (the fade of the group's record)
 *     weight = rgb(a) * ramp * intensity(a) * alpha * m
 *
 * with m = size / epsilon for "add" where the mode's peak grows with the disc (smooth:
 * a bigger disc is a taller cone), 1 / epsilon for "over" there (the rasteriser's final
 * scale, exposure * epsilon, makes it the premultiplied colour again), else 1. The tint
 * record's w is alpha for an "over" particle, 0 for an "add" one. Every
 * weight is divided by the frame's light scale (LOOK_INV_LIGHT: a bound of them all,
 * so HDR light fits the rasterisers' fixed point; the host multiplies the image back).
 * LOOK_SIZES: the screen record's radius is scaled by size / epsilon (the projection
 * drew epsilon), so perspective still shrinks it with depth. */
#ifndef PARTICLES_LOOK_H
#define PARTICLES_LOOK_H

#ifdef LOOK_DEFOCUS
#ifdef PRECISION_DOUBLE
typedef double2 real2;
#else
typedef float2 real2;
#endif
#endif
/* The look buffer's header (the ramp's numbers, LOOK_HEADER reals) and its 16 stops
 * come first (tint.cl), then the groups' records. */
#define LOOK_HEADER 8
#define TABLE_START (LOOK_HEADER + 4 * 16)
#define LOOK_RECORD 16
#define LIFE_SAMPLES 257

#define LOOK_INV_LIGHT 5
#define LOOK_INV_EPSILON 6
#define LOOK_PEAK_SIZED 7

#ifdef HAS_LIFETIME
#define PARTICLE_DEATH(i) (particle_death[i])
#else
#define PARTICLE_DEATH(i) (-1)
#endif

#ifdef PARTICLE_LOOKS
/* A table of LIFE_SAMPLES samples at a in [0, 1], linear between them. */
inline real life_at(__global const real *table, real a, int stride, int channel)
{
    const real x = a * (real)(LIFE_SAMPLES - 1);
    const int k = min((int)x, LIFE_SAMPLES - 2);
    const real f = x - (real)k;
    const real lo = table[k * stride + channel], hi = table[(k + 1) * stride + channel];
    return lo + (hi - lo) * f;
}

/* A record's number: its table at a, or the record's value. */
inline real look_number(__global const real *look, __global const real *rec, int slot,
                        int lut, real a)
{
    const int at = (int)rec[lut];
    return at < 0 ? rec[slot] : life_at(look + at, a, 1, 0);
}
#endif

#ifdef PARTICLE_LOOKS
typedef struct {
    real4 rgb;        /* colour (the record's, or over life) */
    real size;        /* disc radius in scene units, the size draw applied */
    real opacity;
    real intensity;
    real fade;        /* the group's fade in and out */
    int over;         /* composited "over" */
} particle_look_t;

/* pc: the particle's particle_color record (x its size draw, w its emitter index). */
inline particle_look_t particle_look(__global const real *look, real4 pc, int death,
                                     real birth, real now)
{
    particle_look_t out;
    __global const real *rec = look + TABLE_START + LOOK_RECORD * ((int)pc.w + 1);
    real life = R(0);
    const real span = (real)death - birth;
    if (death >= 0 && span > R(0))
        life = clamp((now - birth) / span, R(0), R(1));
    const int color_at = (int)rec[14];
    if (color_at < 0)
        out.rgb = (real4)(rec[3], rec[4], rec[5], R(0));
    else
        out.rgb = (real4)(life_at(look + color_at, life, 3, 0),
                          life_at(look + color_at, life, 3, 1),
                          life_at(look + color_at, life, 3, 2), R(0));
    out.size = look_number(look, rec, 0, 11, life) * (rec[6] + (rec[7] - rec[6]) * pc.x);
    out.opacity = look_number(look, rec, 1, 12, life);
    out.intensity = look_number(look, rec, 2, 13, life);
    out.over = rec[10] > R(0);
    real fade = R(1);
    const real age = now - birth;
#ifdef FADE_IN
    if (rec[8] > R(0))
        fade *= clamp(age / rec[8], R(0), R(1));
#endif
#if defined(FADE_OUT) && defined(HAS_LIFETIME)
    if (death >= 0 && rec[9] > R(0))
        fade *= clamp(((real)death + R(1) - now) / rec[9], R(0), R(1));
#endif
    out.fade = fade;
    return out;
}
#endif

#endif
