"""A particle's look: its colour and its fade, computed per particle on the device.

A scene with no colour anywhere (no emitter ``color``, no ``render.color``) and no
``render.fade`` renders one channel, every particle at full weight: the paper's grey
renderer, unchanged. Otherwise a *tint* pass (``kernels/tint.cl``) runs after the
projection and gives every drawn particle its weights, one per channel (3 for colour,
1 for a grey scene that fades), each in [0, 1]:

    tint = emitter colour (white for initial particles) * ramp(attribute) * fade

- the ramp (``render.color``): the attribute ``by`` (``age``: frames since birth;
  ``speed``: |v| in scene units per time unit; ``depth``: the camera depth;
  ``emitter``: the emitter's index, -1 for an initial particle) mapped linearly from
  ``range`` to [0, 1] and clamped, then through the ramp's stops (linear between them,
  held past the ends);
- the fade (``render.fade``): ``min(1, age / in)`` times, for a particle that dies,
  ``min(1, (last frame seen + 1 - now) / out)``;
- each weight is clamped to [0, 1] (a colour channel past 1 is full strength).

The rasterisers multiply a particle's profile by its weights, per channel (exact and
splat alike). :class:`Look` is what a scene needs for that (buffers, defines, the
numbers of the ramp); :func:`tint_reference` is the same arithmetic in NumPy.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from particles.integrators import INTEGRATORS
from particles.runtime.defines import Define
from particles.scene.curves import OverLife, value_at
from particles.scene.model import Emitter, System
from particles.scene.modes import MODES

#: Stops a ramp may have (kernels/tint.cl's table).
MAX_STOPS = 16
#: Reals of the look's parameter buffer before the stops (tint.cl names them).
LOOK_HEADER = 8


@dataclass(frozen=True)
class Look:
    """What rendering a scene's colours and fades takes."""

    channels: int  # 1 grey, 3 colour
    tinted: bool  # a tint pass runs (colour or fade)
    emitter_colors: bool  # particle_color holds each particle's emitter colour and index
    births: bool  # particle_birth holds each particle's birth time (age, fade)
    by: str | None  # the ramp's attribute
    fade_in: float
    fade_out: float
    #: Some emitter has a ``look`` (tint.cl's PARTICLE_LOOKS: the per-emitter table).
    looks: bool = False
    #: Discs have sizes of their own (a look's size): the tint pass rescales them.
    sized: bool = False
    #: Some particles are composited "over" (the exact rasteriser's OVER).
    over: bool = False
    #: A look's number is a curve over frames: the table is uploaded when it changes.
    animated: bool = False
    #: Reals of the look buffer (its header, the ramp's stops, the looks' table).
    table_reals: int = 0

    @property
    def needs_color_buffer(self) -> bool:
        return self.emitter_colors or self.by == "emitter" or self.looks

    def defines(self, velocity_from_prev: bool) -> dict[str, Define]:
        """tint.cl's structure."""
        out: dict[str, Define] = {"TINT_CHANNELS": self.channels}
        if self.needs_color_buffer:
            out["PARTICLE_COLORS"] = True
        if self.looks:
            # The emitters' colours are in the look table; particle_color.x holds each
            # particle's size draw instead.
            out["PARTICLE_LOOKS"] = True
            if self.sized:
                out["LOOK_SIZES"] = True
        elif self.emitter_colors:
            out["EMITTER_COLORS"] = True
        if self.births:
            out["PARTICLE_BIRTHS"] = True
        if self.by is not None:
            out[f"COLOR_BY_{self.by.upper()}"] = True
            if self.by == "speed" and velocity_from_prev:
                out["VELOCITY_FROM_PREV"] = True
        if self.fade_in > 0:
            out["FADE_IN"] = True
        if self.fade_out > 0:
            out["FADE_OUT"] = True
        return out


def look_of(system: System) -> Look:
    render = system.render
    ramp = render.color
    fade = render.fade
    looks = [k for k in (system.initial_particles.look, *(e.look for e in system.emitters))
             if k is not None]
    emitter_colors = any(e.color is not None for e in system.emitters)
    look_colors = any(k.color is not None or k.color_over_life is not None for k in looks)
    lit = bool(render.lights) and any(k.blend == "over" for k in looks)
    channels = 3 if (emitter_colors or look_colors or lit or ramp is not None) else 1
    fade_in = fade.fade_in if fade is not None else 0.0
    fade_out = fade.fade_out if fade is not None else 0.0
    by = ramp.by if ramp is not None else None
    look_fades = [k.fade for k in looks if k.fade is not None]
    births = (by == "age" or fade_in > 0 or bool(looks))
    tinted = channels == 3 or fade_in > 0 or fade_out > 0 or bool(looks)
    return Look(channels, tinted, emitter_colors, births, by,
                max([fade_in, *(f.fade_in for f in look_fades)]),
                max([fade_out, *(f.fade_out for f in look_fades)]),
                looks=bool(looks), sized=render.particle_sizes, over=render.over,
                animated=bool(looks) and looks_animated(system),
                table_reals=TABLE_START + look_table(system, 0.0)[0].size if looks else 0)


#: Header slots of the look buffer used by the emitters' looks (tint.cl's names).
LOOK_INV_LIGHT, LOOK_INV_EPSILON, LOOK_PEAK_SIZED = 5, 6, 7
#: Where the per-group records start (after the header and the ramp's stops).
TABLE_START = LOOK_HEADER + 4 * MAX_STOPS
#: Reals of one group's record (tint.cl's LOOK_RECORD): group 0 is the initial
#: particles, group k + 1 emitter k's.
LOOK_RECORD = 16
(REC_SIZE, REC_OPACITY, REC_INTENSITY, REC_RGB, REC_SIZE_LO, REC_SIZE_HI, REC_FADE_IN,
 REC_FADE_OUT, REC_OVER, REC_LUT_SIZE, REC_LUT_OPACITY, REC_LUT_INTENSITY,
 REC_LUT_COLOR) = (0, 1, 2, 3, 6, 7, 8, 9, 10, 11, 12, 13, 14)
#: Samples of a curve over life, at ages k / (LIFE_SAMPLES - 1); the kernel interpolates
#: linearly between them (the error this leaves is tested against the curve itself).
LIFE_SAMPLES = 257


def _life_table(value: OverLife, low: float, high: float) -> np.ndarray:
    """A curve over life sampled at LIFE_SAMPLES ages, held to the number's range."""
    ages = np.linspace(0.0, 1.0, LIFE_SAMPLES)
    return np.clip(np.asarray(value(ages), dtype=np.float64), low, high)


def _ramp_peak(system: System) -> float:
    ramp = system.render.color
    return max([1.0] + [max(c) for _, c in ramp.ramp]) if ramp is not None else 1.0


def look_table(system: System, frame: float) -> tuple[np.ndarray, float]:
    """The emitters' looks at ``frame`` as tint.cl reads them: one record a group
    (:data:`LOOK_RECORD` reals, from :data:`TABLE_START`), then the curves over life
    sampled (:data:`LIFE_SAMPLES` each; a colour's three channels interleaved); and the
    frame's light scale S, the bound of every weight: weights are divided by S (so that
    the rasterisers' fixed point and the splat's levels hold HDR light) and the image
    multiplied by it."""
    render = system.render
    eps = render.epsilon
    sized_peak = MODES[render.mode].peak(2.0) != MODES[render.mode].peak(1.0)
    groups = len(system.emitters) + 1
    records = np.zeros((groups, LOOK_RECORD))
    luts: list[np.ndarray] = []
    base = TABLE_START + groups * LOOK_RECORD
    bound = 0.0
    default_fade = render.fade
    # Lit "over" particles: their colour times the light reaching them (render.lights).
    lit = light_bound(render)

    def number(rec: np.ndarray, slot: int, lut_slot: int, value, low: float, high: float
               ) -> float:
        nonlocal base
        if isinstance(value, OverLife):
            table = _life_table(value, low, high)
            rec[lut_slot] = base
            luts.append(table)
            base += table.size
            rec[slot] = table[0]
            return float(table.max())
        rec[lut_slot] = -1.0
        rec[slot] = float(np.clip(value_at(value, frame), low, high))
        return float(rec[slot])

    for g in range(groups):
        emitter: Emitter | None = system.emitters[g - 1] if g else None
        look = emitter.look if emitter is not None else system.initial_particles.look
        rec = records[g]
        size = look.size if look is not None and look.size is not None else eps
        top_size = number(rec, REC_SIZE, REC_LUT_SIZE, size, 1e-30, np.inf)
        top_opacity = number(rec, REC_OPACITY, REC_LUT_OPACITY,
                             look.opacity if look else 1.0, 0.0, 1.0)
        top_intensity = number(rec, REC_INTENSITY, REC_LUT_INTENSITY,
                               look.intensity if look else 1.0, 0.0, np.inf)
        lo, hi = look.size_range if look is not None and look.size_range else (1.0, 1.0)
        rec[REC_SIZE_LO], rec[REC_SIZE_HI] = lo, hi
        color = (look.color if look is not None and look.color is not None
                 else (emitter.color if emitter is not None and emitter.color else None))
        rec[REC_RGB:REC_RGB + 3] = color if color is not None else (1.0, 1.0, 1.0)
        rec[REC_LUT_COLOR] = -1.0
        top_rgb = max(rec[REC_RGB:REC_RGB + 3])
        if look is not None and look.color_over_life is not None:
            stops = look.color_over_life
            ages = np.linspace(0.0, 1.0, LIFE_SAMPLES)
            t = np.array([x[0] for x in stops])
            c = np.array([x[1] for x in stops], dtype=np.float64)
            table = np.stack([np.interp(ages, t, c[:, k]) for k in range(3)], axis=1)
            rec[REC_LUT_COLOR] = base
            luts.append(table.ravel())
            base += table.size
            top_rgb = float(table.max())
        fade = look.fade if look is not None and look.fade is not None else default_fade
        if fade is not None:
            rec[REC_FADE_IN], rec[REC_FADE_OUT] = fade.fade_in, fade.fade_out
        over = look is not None and look.blend == "over"
        rec[REC_OVER] = 1.0 if over else 0.0
        if over:
            light = (top_intensity * top_opacity * top_rgb * lit
                     / (eps if sized_peak else 1.0))
        else:
            light = top_intensity * top_opacity * top_rgb * (
                top_size * hi / eps if sized_peak else 1.0)
        bound = max(bound, light)
    scale = max(1.0, bound * _ramp_peak(system))
    parts = [records.ravel(), *luts]
    return np.concatenate(parts), scale


def light_bound(render) -> float:
    """The most light an "over" particle can get (the ambient and every light
    unshadowed, the largest channel; 1 without lights: unlit colours are as given)."""
    from particles.scene.model import most

    if not render.lights:
        return 1.0
    return max(render.ambient) + sum(max(x.color) * most(x.intensity) for x in render.lights)


def over_size_bound(system: System, frame: float) -> float:
    """The largest disc radius (scene units) an "over" particle can have at ``frame``:
    the lights bin them in cells twice as wide (:mod:`particles.render.lights`)."""
    eps = system.render.epsilon
    out = 0.0
    for look in (system.initial_particles.look, *(e.look for e in system.emitters)):
        if look is None or look.blend != "over":
            continue
        size = look.size if look.size is not None else eps
        top = (float(_life_table(size, 1e-30, np.inf).max()) if isinstance(size, OverLife)
               else float(value_at(size, frame)))
        out = max(out, top * (look.size_range[1] if look.size_range else 1.0))
    return out


def look_params_at(system: System, frame: float) -> tuple[np.ndarray, float]:
    """tint.cl's whole look buffer at ``frame`` (float64) and the frame's light scale
    (1 without emitter looks)."""
    out = look_params(system)
    if not look_of(system).looks:
        return out, 1.0
    table, scale = look_table(system, frame)
    render = system.render
    out[LOOK_INV_LIGHT] = 1.0 / scale
    out[LOOK_INV_EPSILON] = 1.0 / render.epsilon
    out[LOOK_PEAK_SIZED] = float(MODES[render.mode].peak(2.0) != MODES[render.mode].peak(1.0))
    return np.concatenate([out, table]), scale


def look_values(system: System) -> np.ndarray | Callable[[float], tuple[np.ndarray, float]]:
    """What a :class:`~particles.render.pipeline.Renderer` takes as its look buffer: the
    fixed numbers, or with emitter looks the function of the frame giving them and the
    frame's light scale."""
    if not look_of(system).looks:
        return look_params(system)
    return lambda frame: look_params_at(system, frame)


def looks_animated(system: System) -> bool:
    """Whether the look buffer changes from frame to frame (a look's curve over frames,
    a light's colour or direction animated)."""
    from particles.scene.curves import animated

    return any(k is not None and animated(k) for k in
               (system.initial_particles.look, *(e.look for e in system.emitters)))


def particle_draws(ids: np.ndarray, seed: int) -> np.ndarray:
    """Each particle's size draw in [0, 1) from its id and the scene's seed
    (splitmix64): the same for a particle all its life, in a run and from a cache."""
    with np.errstate(over="ignore"):
        z = (np.asarray(ids, dtype=np.uint64) + np.uint64(seed % 2**64)
             + np.uint64(0x9E3779B97F4A7C15))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(40)).astype(np.float64) / float(2**24)


def ramp_range(system: System) -> tuple[float, float]:
    """The attribute values the ramp's ends stand for."""
    ramp = system.render.color
    if ramp.range is not None:
        return ramp.range
    if ramp.by == "emitter":
        return (0.0, float(max(1, len(system.emitters) - 1)))
    return (0.0, 1.0)


def look_params(system: System) -> np.ndarray:
    """tint.cl's numbers: range low, 1 / span, stops, fade in, fade out, then the stops
    (position, r, g, b) (float64; the caller casts)."""
    out = np.zeros(LOOK_HEADER + 4 * MAX_STOPS)
    ramp = system.render.color
    fade = system.render.fade
    if ramp is not None:
        lo, hi = ramp_range(system)
        out[0], out[1], out[2] = lo, 1.0 / (hi - lo), len(ramp.ramp)
        for k, (t, color) in enumerate(ramp.ramp):
            out[LOOK_HEADER + 4 * k: LOOK_HEADER + 4 * k + 4] = (t, *color)
    if fade is not None:
        out[3], out[4] = fade.fade_in, fade.fade_out
    return out


def ramp_colors(system: System, values: np.ndarray) -> np.ndarray:
    """The ramp's colour (n, 3) at attribute ``values`` (NumPy reference)."""
    ramp = system.render.color
    lo, hi = ramp_range(system)
    t = np.clip((np.asarray(values, dtype=np.float64) - lo) / (hi - lo), 0.0, 1.0)
    stops = np.array([s[0] for s in ramp.ramp])
    colors = np.array([s[1] for s in ramp.ramp])
    return np.stack([np.interp(t, stops, colors[:, c]) for c in range(3)], axis=1)


def tint_reference(system: System, *, colors: np.ndarray | None, ages: np.ndarray,
                   speeds: np.ndarray | None, depths: np.ndarray | None,
                   emitters: np.ndarray, remaining: np.ndarray | None) -> np.ndarray:
    """Each particle's weights (n, channels) in NumPy: the module docstring's formula.

    ``remaining``: frames until a mortal particle is last seen, plus 1 (inf: immortal)."""
    look = look_of(system)
    n = len(ages)
    rgb = np.ones((n, 3)) if colors is None else np.asarray(colors, dtype=np.float64)
    if look.by is not None:
        values = {"age": ages, "speed": speeds, "depth": depths,
                  "emitter": np.asarray(emitters, dtype=np.float64)}[look.by]
        rgb = rgb * ramp_colors(system, values)
    fade = np.ones(n)
    if look.fade_in > 0:
        fade *= np.clip(ages / look.fade_in, 0.0, 1.0)
    if look.fade_out > 0 and remaining is not None:
        fade *= np.clip(remaining / look.fade_out, 0.0, 1.0)
    if look.channels == 1:
        return np.clip(fade, 0.0, 1.0)[:, None]
    return np.clip(rgb * fade[:, None], 0.0, 1.0)


def tint_defines(system: System, shared: Mapping[str, Define], *,
                 velocity_from_prev: bool | None = None) -> dict[str, Define]:
    """tint.cl's whole structure for ``system``: the scene's ``shared`` defines (the
    precision, who is alive) and the look's; a fade out needs deaths, so a scene whose
    particles never die has none. ``velocity_from_prev``: whether the motion buffer holds
    the previous position (None: as the scene's integrator stores it; False for frames
    drawn from a point cache, which stores velocities whatever the integrator)."""

    verlet = (INTEGRATORS[system.integration.kernel].motion == "previous"
              if velocity_from_prev is None else velocity_from_prev)
    look = look_of(system)
    defines = dict(shared) | look.defines(verlet)
    if "HAS_LIFETIME" not in shared:
        defines.pop("FADE_OUT", None)
    camera = system.render.camera
    if look.sized and camera is not None and camera.depth_of_field:
        defines["LOOK_DEFOCUS"] = True
    if look.over and system.render.lights:
        defines["LIGHTS"] = True  # the "over" particles' colours are lit (light.cl)
    return defines


class LookValues(NamedTuple):
    """Each particle's look at one frame, the numbers of kernels/look.h (n rows)."""

    rgb: np.ndarray  # (n, 3) colour: the look's (constant or over life), else the emitter's
    intensity: np.ndarray
    opacity: np.ndarray
    fade: np.ndarray  # the group's fade in and out
    size: np.ndarray  # disc radius, scene units, the size draw applied
    over: np.ndarray  # bool: composited "over"


def look_values_of(system: System, now: float, *, emitters: np.ndarray, ages: np.ndarray,
                   deaths: np.ndarray | None, ids: np.ndarray, seed: int | None = None
                   ) -> LookValues:
    """The looks' numbers per particle in NumPy, written from the scene rather than from
    its packed table (curves over life evaluated exactly; the device samples them:
    :data:`LIFE_SAMPLES`). ``deaths``: death indices (-1 never; None: none die)."""
    render = system.render
    eps = render.epsilon
    n = len(ages)
    ages = np.asarray(ages, np.float64)
    emitters = np.asarray(emitters)
    births = now - ages
    life = np.zeros(n)
    if deaths is not None:
        span = np.asarray(deaths, np.float64) - births
        ok = (np.asarray(deaths) >= 0) & (span > 0)
        life[ok] = np.clip((now - births[ok]) / span[ok], 0.0, 1.0)
    draws = particle_draws(ids, system.seed if seed is None else seed)
    out = LookValues(np.ones((n, 3)), np.ones(n), np.ones(n), np.ones(n), np.full(n, eps),
                     np.zeros(n, bool))
    for g in range(-1, len(system.emitters)):
        where = emitters == g
        count = int(where.sum())
        if not count:
            continue
        emitter = system.emitters[g] if g >= 0 else None
        look = emitter.look if emitter is not None else system.initial_particles.look

        def at(value, where=where, count=count):
            if isinstance(value, OverLife):
                return np.asarray(value(life[where]), np.float64)
            return np.full(count, float(value_at(value, now)))

        if look is not None:
            size = at(look.size) if look.size is not None else np.full(count, eps)
            if look.size_range is not None:
                lo, hi = look.size_range
                size = size * (lo + (hi - lo) * draws[where])
            out.size[where] = size
            out.opacity[where] = np.clip(at(look.opacity), 0, 1)
            out.intensity[where] = np.maximum(at(look.intensity), 0)
            out.over[where] = look.blend == "over"
        if look is not None and look.color_over_life is not None:
            t = np.array([x[0] for x in look.color_over_life])
            c = np.array([x[1] for x in look.color_over_life], np.float64)
            out.rgb[where] = np.stack([np.interp(life[where], t, c[:, k]) for k in range(3)],
                                      axis=1)
        else:
            color = (look.color if look is not None and look.color is not None
                     else (emitter.color if emitter is not None and emitter.color else
                           (1.0, 1.0, 1.0)))
            out.rgb[where] = np.asarray(color, np.float64)
        fade = look.fade if look is not None and look.fade is not None else render.fade
        f = np.ones(count)
        if fade is not None and fade.fade_in > 0:
            f *= np.clip(ages[where] / fade.fade_in, 0, 1)
        if fade is not None and fade.fade_out > 0 and deaths is not None:
            d = np.asarray(deaths)[where]
            f *= np.where(d >= 0, np.clip((d + 1.0 - now) / fade.fade_out, 0, 1), 1.0)
        out.fade[where] = f
    return out


def looks_reference(system: System, now: float, *, emitters: np.ndarray, ages: np.ndarray,
                    deaths: np.ndarray | None, ids: np.ndarray, seed: int | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The emitters' looks per particle in NumPy (kernels/tint.cl's formula, from
    :func:`look_values_of`): the weights (n, channels) before the light scale, the
    alphas (n,) (0 for "add") and the disc sizes (n,) in scene units."""
    render = system.render
    eps = render.epsilon
    sized_peak = MODES[render.mode].peak(2.0) != MODES[render.mode].peak(1.0)
    v = look_values_of(system, now, emitters=emitters, ages=ages, deaths=deaths, ids=ids,
                       seed=seed)
    a = v.opacity * v.fade
    m = np.where(v.over, 1.0 / eps, v.size / eps) if sized_peak else np.ones_like(a)
    weights = v.rgb * (v.intensity * a * m)[:, None]
    alpha = np.where(v.over, a, 0.0)
    if look_of(system).channels == 1:
        weights = weights[:, :1]
    return weights, alpha, v.size
