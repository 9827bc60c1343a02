"""Choices made from a pre-roll of the run: the default view and ``exposure: "auto"``.

A scene that gives no view (no ``render.center``/``width``, no ``camera``) is framed by
the loader from the places it names (initial particles, emitters, forces). What the run
shows can be elsewhere: a fountain's spray, an emitter's trail. So before its first
frame is drawn, a simulation runs a *pre-roll* (:func:`particles.preroll.preroll`): the same
scene, seed and device simulated on its own for :data:`PREROLL_FRAMES` frames (nothing
rendered for the view, nothing written), and

- the view (original orthographic, down -z) frames the 0.5 % - 99.5 % range of the live
  particles' x and y over those frames (so that a few strays do not shrink the
  picture), with the loader's margin (:data:`particles.scene.camera.FRAME_MARGIN`);
- ``exposure: "auto"`` renders sample frames at exposure 1 (:func:`exposure_samples`:
  by default frame 1 and every :data:`EXPOSURE_EVERY` th of the first
  :data:`EXPOSURE_FRAMES`; with ``render.exposureFrames: [first, last]``, at most
  :data:`EXPOSURE_SAMPLES` frames spread evenly from first to last, both included) and
  chooses the one exposure that puts the 99.5th percentile of each sample's lit pixels
  (brightest channel) at or under :data:`EXPOSURE_TARGET` of the tonemap (just under
  white for ``clip``): the brightest sample's percentile decides, so that in a shot
  whose light grows no sampled frame (the last of the range included) has more than
  0.5 % of its lit pixels past the target. One value for the whole sequence, so nothing
  flickers. A shot that brightens over its length names its range (say
  ``[1, 120]`` for 120 frames): the pre-roll cannot know the run's length.

The pre-roll costs those frames once (``plan`` says so); a scene with all-pairs forces
over :data:`PREROLL_PAIR_LIMIT` particles skips it for the view and keeps the loader's
framing. Deterministic: the pre-roll is the run's own first frames.
"""

from __future__ import annotations

import numpy as np

from particles.forces.kind import PAIR
from particles.scene.limits import light_range
from particles.scene.model import Render, System
from particles.scene.modes import MODES

#: Frames simulated to frame the default view (the CLI's default length).
PREROLL_FRAMES = 120
#: Frames sampled for ``exposure: "auto"``, and the step between samples.
EXPOSURE_FRAMES = 24
EXPOSURE_EVERY = 4
#: The most frames rendered for ``render.exposureFrames`` (its cost stays bounded
#: however long the range: the pre-roll simulates up to its last frame, renders these).
EXPOSURE_SAMPLES = 12
#: The percentile of lit pixels that auto exposure places, and where (linear light).
EXPOSURE_PERCENTILE = 99.5
EXPOSURE_TARGET = {"clip": 0.9, "filmic": 2.0, "luminance": 2.0}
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
        frames = max(frames, exposure_samples(system.render)[-1])
    return frames


def exposure_samples(render: Render) -> list[int]:
    """The frames (ascending, from 1) whose light ``exposure: "auto"`` is chosen from."""
    if render.exposure_frames is None:
        return [f for f in range(1, EXPOSURE_FRAMES + 1) if f == 1 or f % EXPOSURE_EVERY == 0]
    first, last = (int(f) for f in render.exposure_frames)
    count = min(EXPOSURE_SAMPLES, last - first + 1)
    return sorted({int(f) for f in np.round(np.linspace(first, last, count))})


def within_light(exposure: float, render: Render) -> float:
    """``exposure`` held within what float32 frames hold (particles.scene.limits): a
    pre-roll whose lit pixels are barely lit (or blindingly) must not choose an exposure
    the scene could not have been given."""

    peak = MODES[render.mode].peak(float(render.epsilon))
    least, most = light_range()
    return min(max(exposure, least / peak), most / peak)


def auto_exposure(images: list[np.ndarray], tonemap: str) -> float:
    """The exposure that puts the :data:`EXPOSURE_PERCENTILE` of each of ``images``'
    lit pixels (rendered at exposure 1) at or under :data:`EXPOSURE_TARGET`: the
    brightest image's decides; 1 when nothing is lit."""
    levels = [float(np.percentile(im[im > 0], EXPOSURE_PERCENTILE))
              for im in images if (im > 0).any()]
    level = max((v for v in levels if np.isfinite(v)), default=0.0)
    if level <= 0:
        return 1.0
    return EXPOSURE_TARGET[tonemap] / level
