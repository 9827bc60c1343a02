"""Output sinks: what a run writes (see :class:`~particles.sinks.base.Sink`).

- :class:`PngSink`: one PNG per frame into a folder (``run -o DIR``);
- :class:`EnergyLogSink`: a CSV of energies per frame (``run --energy-log FILE``).
"""

from particles.sinks.base import IMAGE, STATE, FrameOutput, Sink
from particles.sinks.energy_log import EnergyLogSink
from particles.sinks.frames import PngSink, frame_name

__all__ = ["IMAGE", "STATE", "EnergyLogSink", "FrameOutput", "PngSink", "Sink", "frame_name"]
