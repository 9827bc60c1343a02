"""Choices made from a pre-roll of the run: the default view and ``exposure: "auto"``.

A scene that gives no view (no ``render.center``/``width``, no ``camera``) is framed by
the loader from the places it names (initial particles, emitters, forces). What the run
shows can be elsewhere: a fountain's spray, an emitter's trail. So before its first
frame is drawn, a :class:`~particles.simulation.Simulation` runs a *pre-roll*: the same
scene, seed and device simulated on its own for :data:`PREROLL_FRAMES` frames (nothing
rendered for the view, nothing written), and

- the view (original orthographic, down -z) frames the 0.5 % - 99.5 % range of the live
  particles' x and y over those frames (so that a few strays do not shrink the
  picture), with the loader's margin (:data:`particles.render.camera.FRAME_MARGIN`);
- ``exposure: "auto"`` renders every :data:`EXPOSURE_EVERY` th of the first
  :data:`EXPOSURE_FRAMES` frames at exposure 1 and chooses the one exposure that puts
  the 99.5th percentile of the lit pixels (brightest channel) at
  :data:`EXPOSURE_TARGET` of the tonemap (just under white for ``clip``): one value for
  the whole sequence, so nothing flickers.

The pre-roll costs those frames once (``plan`` says so); a scene with all-pairs forces
over :data:`PREROLL_PAIR_LIMIT` particles skips it for the view and keeps the loader's
framing. Deterministic: the pre-roll is the run's own first frames.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from particles.forces.kind import PAIR
from particles.render.camera import OrthographicCamera
from particles.scene.model import Render, System

if TYPE_CHECKING:
    from particles.runtime import Runtime

#: Frames simulated to frame the default view (the CLI's default length).
PREROLL_FRAMES = 120
#: Frames sampled for ``exposure: "auto"``, and the step between samples.
EXPOSURE_FRAMES = 24
EXPOSURE_EVERY = 4
#: The percentile of lit pixels that auto exposure places, and where (linear light).
EXPOSURE_PERCENTILE = 99.5
EXPOSURE_TARGET = {"clip": 0.9, "filmic": 2.0}
#: The percentiles of x and y the view frames.
VIEW_PERCENTILES = (0.5, 99.5)
#: All-pairs scenes larger than this keep the loader's framing (a pre-roll would cost
#: what the run costs).
PREROLL_PAIR_LIMIT = 4096


def needs_view(system: System) -> bool:
    """Whether the default view is framed from a pre-roll."""
    render = system.render
    if not render.auto_view or render.camera is not None:
        return False
    pairs = any(f.kind.role == PAIR for f in system.forces)
    return not (pairs and system.initial_particles.total > PREROLL_PAIR_LIMIT)


def preroll_frames(system: System) -> int:
    """Frames the pre-roll simulates (0: none)."""
    frames = PREROLL_FRAMES if needs_view(system) else 0
    if system.render.auto_exposure:
        frames = max(frames, EXPOSURE_FRAMES)
    return frames


def resolve(system: System, runtime: Runtime, seed: int) -> Render:
    """``system``'s render settings with the pre-roll's view and exposure chosen (the
    settings themselves when neither is asked for)."""
    render = system.render
    frames = preroll_frames(system)
    if not frames:
        return render
    from particles.simulation import Simulation

    probe_render = replace(render, exposure=1.0, auto_view=False)
    probe = Simulation(replace(system, render=probe_render), runtime=runtime, seed=seed)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    images: list[np.ndarray] = []

    def sample_positions() -> None:
        pos = probe.positions
        if len(pos):
            xs.append(pos[:, 0])
            ys.append(pos[:, 1])

    sample_positions()
    view_frames = PREROLL_FRAMES if needs_view(system) else 0
    for frame in range(1, frames + 1):
        probe.step()
        if frame <= view_frames:
            sample_positions()
    if view_frames and xs:
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            lo, hi = VIEW_PERCENTILES
            x0, x1 = np.percentile(x[ok], [lo, hi])
            y0, y1 = np.percentile(y[ok], [lo, hi])
            view = OrthographicCamera.framing([(x0, y0), (x1, y1)], render.resolution,
                                              render.epsilon)
            render = replace(render, center=view.center, width=view.width)
    if render.auto_exposure:
        probe = Simulation(replace(system, render=replace(render, exposure=1.0,
                                                          auto_view=False)),
                           runtime=runtime, seed=seed)
        for frame in range(1, EXPOSURE_FRAMES + 1):
            probe.step()
            if frame % EXPOSURE_EVERY == 0 or frame == 1:
                image = probe.render()
                images.append(image.max(axis=2) if image.ndim == 3 else image)
        render = render.with_exposure(_within_light(auto_exposure(images, render.tonemap),
                                                    render))
    return render


def _within_light(exposure: float, render: Render) -> float:
    """``exposure`` held within what float32 frames hold (particles.scene.limits): a
    pre-roll whose lit pixels are barely lit (or blindingly) must not choose an exposure
    the scene could not have been given."""
    from particles.render.modes import MODES
    from particles.scene.limits import light_range

    peak = MODES[render.mode].peak(float(render.epsilon))
    least, most = light_range()
    return min(max(exposure, least / peak), most / peak)


def auto_exposure(images: list[np.ndarray], tonemap: str) -> float:
    """The exposure that puts the lit pixels' :data:`EXPOSURE_PERCENTILE` of ``images``
    (rendered at exposure 1) at :data:`EXPOSURE_TARGET`; 1 when nothing is lit."""
    lit = np.concatenate([im[im > 0].ravel() for im in images]) if images else np.empty(0)
    if not lit.size:
        return 1.0
    level = float(np.percentile(lit, EXPOSURE_PERCENTILE))
    if not np.isfinite(level) or level <= 0:
        return 1.0
    return EXPOSURE_TARGET[tonemap] / level
