"""The pre-roll: the default view and exposure "auto", chosen from a run's own frames
(its first for the view; for the exposure, frames spread over the whole shot, or over
those ``render.exposureFrames`` names) simulated once on their own
(:mod:`particles.render.auto` has the rules and says what they cost).

It runs before the first frame is drawn (:meth:`particles.core.SimulationCore.
choose_view`), on probe runs of the same scene, device and seed, so that the chosen
view and exposure are those of the frames the run will draw.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np

from particles.render import auto
from particles.scene.camera import OrthographicCamera
from particles.scene.model import Render, System


class Probe(Protocol):
    """What the pre-roll reads of a probe run."""

    @property
    def positions(self) -> np.ndarray: ...

    def step(self, frames: int = 1) -> None: ...

    def render(self) -> np.ndarray: ...


def preroll(system: System, probe: Callable[[System], Probe],
            length: int = auto.PREROLL_FRAMES) -> Render:
    """``system``'s render settings with the pre-roll's view and exposure chosen (the
    settings themselves when neither is asked for) for a shot of ``length`` frames;
    ``probe(scene)`` starts a run of ``scene`` on the run's own device and seed.

    Its cost: :data:`~particles.render.auto.PREROLL_FRAMES` frames simulated for the
    default view, then, for exposure "auto", a second probe simulated up to the last
    sample frame (the shot's last, unless ``render.exposureFrames`` says otherwise:
    as many frames as the run simulates) and at most
    :data:`~particles.render.auto.EXPOSURE_SAMPLES` frames rendered; nothing is written,
    and each probe's state is freed when it is done."""
    render = system.render
    frames = auto.preroll_frames(system, length)
    if not frames:
        return render
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    images: list[np.ndarray] = []
    view_frames = auto.PREROLL_FRAMES if auto.needs_view(system) else 0
    if view_frames:
        probe_render = dataclasses.replace(render, exposure=1.0, auto_view=False)
        probe_run = probe(dataclasses.replace(system, render=probe_render))

        def sample_positions() -> None:
            pos = probe_run.positions
            if len(pos):
                xs.append(pos[:, 0])
                ys.append(pos[:, 1])

        sample_positions()
        for _ in range(view_frames):  # no further: nothing past them is read
            probe_run.step()
            sample_positions()
    if view_frames and xs:
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            lo, hi = auto.VIEW_PERCENTILES
            x0, x1 = np.percentile(x[ok], [lo, hi])
            y0, y1 = np.percentile(y[ok], [lo, hi])
            view = OrthographicCamera.framing([(x0, y0), (x1, y1)], render.resolution,
                                              render.epsilon)
            render = dataclasses.replace(render, center=view.center, width=view.width)
    if render.auto_exposure:
        settings = dataclasses.replace(render, exposure=1.0, auto_view=False)
        probe_run = probe(dataclasses.replace(system, render=settings))
        frame = 0
        for sample in auto.exposure_samples(render, length):
            probe_run.step(sample - frame)
            frame = sample
            image = probe_run.render()
            images.append(image.max(axis=2) if image.ndim == 3 else image)
        render = render.with_exposure(auto.within_light(auto.auto_exposure(images, render.tonemap),
                                                    render))
    return render
