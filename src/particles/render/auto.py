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
  at most :data:`EXPOSURE_SAMPLES` frames spread evenly over the whole shot, frames 1
  to N of a run of N frames, both included; with ``render.exposureFrames: [first,
  last]``, over that range instead) and chooses the one exposure that puts the 99.5th
  percentile of each sample's lit pixels (brightest channel) at or under
  :data:`EXPOSURE_TARGET` of the tonemap (just under white for ``clip``): the brightest
  sample's percentile decides, so that in a shot whose light grows no sampled frame (the
  shot's last included) has more than 0.5 % of its lit pixels past the target. One value
  for the whole sequence, so nothing flickers, and none that drifts: the late frames are
  measured too. A run knows its length N (:meth:`particles.simulation.Simulation.run`,
  ``particles-sim run --frames``; a resumed run, the interrupted run's); a simulation
  driven frame by frame (``step()`` and ``render()``) assumes :data:`PREROLL_FRAMES`,
  the CLI's default length; a render from a cache, the cache's last frame (the run that
  wrote it).

What it costs: the pre-roll simulates up to its last sample frame, the shot's last by
default, so ``exposure: "auto"`` simulates a shot twice (the pre-roll, then the run),
and renders :data:`EXPOSURE_SAMPLES` frames more, however long the shot; the default
view adds :data:`PREROLL_FRAMES` frames simulated on a probe of its own (the exposure's
samples are drawn in the view it chose). ``plan`` says how many frames. A scene whose
simulation is too dear for that gives an exposure, or names a shorter
``exposureFrames`` range (its light measured there only). A scene with all-pairs
forces over :data:`PREROLL_PAIR_LIMIT` particles skips the view's pre-roll and keeps the
loader's framing. Deterministic: the pre-roll is the run's own frames.
"""

from __future__ import annotations

import numpy as np

from particles.forces.kind import PAIR
from particles.scene.limits import light_range
from particles.scene.model import Render, System
from particles.scene.modes import MODES

#: Frames simulated to frame the default view (the CLI's default length); also the
#: length of a shot that is not told its own (a simulation stepped by hand).
PREROLL_FRAMES = 120
#: The most frames rendered for ``exposure: "auto"`` (its cost stays bounded however long
#: the shot or ``render.exposureFrames``' range: the pre-roll simulates up to the last
#: sample frame, renders these).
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


def preroll_frames(system: System, length: int = PREROLL_FRAMES) -> int:
    """Frames the pre-roll of a shot of ``length`` frames simulates (0: none): the view's
    and the exposure's, each on a probe of its own."""
    frames = PREROLL_FRAMES if needs_view(system) else 0
    if system.render.auto_exposure:
        frames += exposure_samples(system.render, length)[-1]
    return frames


def exposure_samples(render: Render, length: int = PREROLL_FRAMES) -> list[int]:
    """The frames (ascending, from 1) whose light ``exposure: "auto"`` is chosen from:
    at most :data:`EXPOSURE_SAMPLES` spread evenly over ``render.exposure_frames``, or
    without it over the whole shot, frames 1 to ``length`` (the run's length)."""
    if render.exposure_frames is None:
        first, last = 1, max(int(length), 1)
    else:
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
