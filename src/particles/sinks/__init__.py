"""Output sinks: what a run writes (see :class:`~particles.sinks.base.Sink`).

- :class:`FrameSequenceSink`: one image per frame into a folder (``run -o DIR``), 8- or
  16-bit PNG or EXR (``--format``);
- :class:`VideoSink`: one ``.mp4`` or ``.webm`` encoded during the run (``--video``);
- :class:`UsdCacheSink`: one USD file of animated points (``--cache FILE.usdc``);
- :class:`PlyCacheSink`: one binary PLY per frame into a folder (``--cache DIR``);
- :class:`EnergyLogSink`: a CSV of energies per frame (``run --energy-log FILE``).

:mod:`particles.sinks.outputs` holds the registries of formats and builds a run's sinks
(:func:`build_sinks`). Modules needing an optional dependency import it only when a
file is written.
"""

from particles.sinks.base import (
    AGES,
    ALPHA,
    COLORS,
    DEATHS,
    DEPTH,
    EMITTERS,
    ENERGY,
    FIXED,
    IDS,
    IMAGE,
    MASSES,
    POSITIONS,
    STATE,
    VELOCITIES,
    FrameOutput,
    Sink,
    Snapshot,
    snapshot_arrays,
)
from particles.sinks.energy_log import EnergyLogSink
from particles.sinks.frames import FORMATS, FrameSequenceSink, frame_name
from particles.sinks.outputs import CACHE_FORMATS, CONTAINERS, build_sinks, cache_format_for
from particles.sinks.ply import PlyCacheSink
from particles.sinks.usd import UsdCacheSink
from particles.sinks.video import VideoSink

__all__ = [
    "AGES",
    "ALPHA",
    "CACHE_FORMATS",
    "COLORS",
    "CONTAINERS",
    "DEATHS",
    "DEPTH",
    "EMITTERS",
    "ENERGY",
    "FIXED",
    "FORMATS",
    "IDS",
    "IMAGE",
    "MASSES",
    "POSITIONS",
    "STATE",
    "VELOCITIES",
    "EnergyLogSink",
    "FrameOutput",
    "FrameSequenceSink",
    "PlyCacheSink",
    "Sink",
    "Snapshot",
    "UsdCacheSink",
    "VideoSink",
    "build_sinks",
    "cache_format_for",
    "frame_name",
    "snapshot_arrays",
]
