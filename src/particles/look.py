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

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from particles.integrators import INTEGRATORS
from particles.runtime.defines import Define
from particles.scene.model import System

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

    @property
    def needs_color_buffer(self) -> bool:
        return self.emitter_colors or self.by == "emitter"

    def defines(self, velocity_from_prev: bool) -> dict[str, Define]:
        """tint.cl's structure."""
        out: dict[str, Define] = {"TINT_CHANNELS": self.channels}
        if self.needs_color_buffer:
            out["PARTICLE_COLORS"] = True
        if self.emitter_colors:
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
    emitter_colors = any(e.color is not None for e in system.emitters)
    channels = 3 if (emitter_colors or ramp is not None) else 1
    fade_in = fade.fade_in if fade is not None else 0.0
    fade_out = fade.fade_out if fade is not None else 0.0
    by = ramp.by if ramp is not None else None
    births = by == "age" or fade_in > 0
    tinted = channels == 3 or fade_in > 0 or fade_out > 0
    return Look(channels, tinted, emitter_colors, births, by, fade_in, fade_out)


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
    defines = dict(shared) | look_of(system).defines(verlet)
    if "HAS_LIFETIME" not in shared:
        defines.pop("FADE_OUT", None)
    return defines
