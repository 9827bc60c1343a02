"""Drawing one state: the projection, tint and rasterisation a frame's image takes.

:func:`draw_state` is what :meth:`particles.core.SimulationCore.render` runs on the
simulation's own buffers, and what ``particles-sim render`` (:mod:`particles.cached`)
runs on buffers filled from a point cache: one code path, so that a frame drawn from a
cache is drawn exactly as the run draws it. It reads only the buffers the renderer reads
(:class:`DrawnBuffers`) and the state's clock, never a simulation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import pyopencl as cl

from particles.render.pipeline import Renderer
from particles.scene.curves import Curve


class DrawnBuffers(Protocol):
    """The device buffers a frame is drawn from (:class:`particles.state.ParticleState`'s
    names and layout)."""

    particle_pos: cl.Buffer
    particle_death: cl.Buffer | None
    particle_color: cl.Buffer | None
    particle_birth: cl.Buffer | None

    @property
    def particle_motion(self) -> cl.Buffer: ...

    @property
    def stores_velocity(self) -> bool: ...


@dataclass(frozen=True)
class DrawnState:
    """One state to draw: its buffers, the slots in use and its clock."""

    buffers: DrawnBuffers
    count: int
    #: Frames simulated to reach it (the tint's ``now``, the animated exposure's frame).
    frame: int
    #: The death index the projection compares (:attr:`Clock.shown_frame`).
    shown_frame: int
    #: The step before the state (position Verlet's velocity is (p - p_prev) / dt_prev);
    #: unused when the buffers store the velocity.
    dt_prev: float
    #: Simulated time a frame lasts (substeps * timestep): motion blur's unit.
    frame_time: float
    #: The projection's range limit (a coordinate past it is counted, not drawn).
    limit: float


def project(renderer: Renderer, state: DrawnState,
            blur: tuple[cl.Buffer, float, float] | None, sample: int,
            check: Callable[[], None]) -> cl.Buffer:
    """The projection step over the slots in use; ``check`` reads its state flags."""
    s = state.buffers
    screen = renderer.project(s.particle_pos, state.count, s.particle_death,
                              state.shown_frame, renderer.has_lifetime, state.limit, blur,
                              sample)
    check()
    return screen


class Drawn(NamedTuple):
    """A drawn frame: its image in linear light, before any tonemap, and the
    premultiplied alpha of its particles composited "over" ((h, w) float32; None in a
    scene without them: additive light covers nothing)."""

    image: np.ndarray
    alpha: np.ndarray | None


def draw_state(renderer: Renderer, state: DrawnState, exposure: float | Curve,
               check: Callable[[], None]) -> Drawn:
    """The frame of ``state`` (:meth:`SimulationCore.render` returns its image);
    ``exposure`` is the scene's (``render.exposure``: an animated one scales the image
    made at its peak), ``check`` is run after every projection (it raises on a state
    found broken)."""
    if not state.count:
        blank = renderer.rasterise(None, 0).image
        over = renderer.settings.over and renderer.tint_channels
        return Drawn(blank, np.zeros(blank.shape[:2], np.float32) if over else None)
    blur = renderer.settings.motion_blur
    if renderer.settings.blur_samples == 1:  # no blur, or the preview's unblurred dots
        image = _draw(renderer, state, None, check)
        alpha = renderer.last_alpha
    else:
        image, alpha = _draw_blurred(renderer, state, blur.offsets(), check)
    if not isinstance(exposure, Curve):
        return Drawn(image, alpha)
    # An animated exposure's frame: the image made at its peak, scaled to this frame.
    scale = exposure(float(state.frame)) / renderer.settings.exposure
    return Drawn((image * np.float32(scale)).astype(np.float32, copy=False), alpha)


def _draw(renderer: Renderer, state: DrawnState, blur: tuple[cl.Buffer, float, float] | None,
          check: Callable[[], None]) -> np.ndarray:
    """One projection, tint and rasterisation (``blur``: the projection's time offset,
    :meth:`Renderer.project`)."""
    screen = project(renderer, state, blur, 0, check)
    tint = _tint(renderer, state, screen, 0)
    return renderer.rasterise(screen, state.count, tint).image


def _tint(renderer: Renderer, state: DrawnState, screen: cl.Buffer, sample: int
          ) -> cl.Buffer | None:
    """The tint pass over ``sample``'s records of ``screen`` (None: an untinted scene)."""
    s = state.buffers
    return renderer.tint(screen, state.count, pos=s.particle_pos, motion=s.particle_motion,
                         death=s.particle_death, color=s.particle_color,
                         birth=s.particle_birth, now=float(state.frame),
                         inv_dt_prev=0.0 if s.stores_velocity else 1.0 / float(state.dt_prev),
                         sample=sample, shown_frame=state.shown_frame)


def _draw_blurred(renderer: Renderer, state: DrawnState, offsets: tuple[float, ...],
                  check: Callable[[], None]) -> tuple[np.ndarray, np.ndarray | None]:
    """Motion blur: the frame drawn at each of ``offsets`` (frames from its time) along
    every particle's velocity, x + v t with t in simulated time (a frame lasts
    ``substeps`` steps), each sample with weight 1 / N, so the total light is the
    unblurred frame's. Every sample's records go into one screen buffer and, tinted,
    its weights into the matching range of one tint buffer (tinted per sample: a depth
    ramp reads the sample's depth), all rasterised once
    (:attr:`Renderer.stacks_samples`). Colours, fades and the state check are the
    frame's own at every sample; only the positions drawn move."""
    s = state.buffers
    blurs = []
    for offset in offsets:
        t = offset * state.frame_time
        if s.stores_velocity:
            blurs.append((s.particle_motion, 0.0, t))
        else:  # position Verlet: v = (p - p_prev) / dt_prev
            blurs.append((s.particle_motion, 1.0, -t / float(state.dt_prev)))
    n = len(offsets)
    if not renderer.stacks_samples:
        # Composited "over": each sample composited on its own, the images averaged
        # (and their coverages, the frame's alpha).
        total = alpha = None
        for k, blur in enumerate(blurs):
            screen = project(renderer, state, blur, k, check)
            image = renderer.rasterise(screen, state.count,
                                       _tint(renderer, state, screen, k)).image
            total = image.astype(np.float64) if total is None else total + image
            cover = renderer.last_alpha
            if cover is not None:
                alpha = cover.astype(np.float64) if alpha is None else alpha + cover
        return ((total * (1.0 / n)).astype(np.float32),
                None if alpha is None else (alpha / n).astype(np.float32))
    # Every sample into one screen buffer, one rasterisation of n times the records.
    tint = None
    for k, blur in enumerate(blurs):
        screen = project(renderer, state, blur, k, check)
        tint = _tint(renderer, state, screen, k)
    total = renderer.rasterise(screen, state.count * n, tint).image.astype(np.float64)
    return (total * (1.0 / n)).astype(np.float32), None
