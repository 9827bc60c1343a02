"""Checks a scene must pass on a device before anything is allocated or simulated.

- :func:`check_memory`: the particle slots a scene needs at the start (or after
  growing) fit the device and the host, and beside them the buffers its frames need
  (image, fixed-point sums, depth, the splat's grid and FFT, the frames being written)
  once it renders, refused with a :class:`SceneError` naming the key that drives them;
- :func:`warn_precision`: a :class:`PrecisionWarning` where float32 cannot resolve the
  scene's motion near its coordinates.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from particles.errors import PrecisionWarning, SceneError
from particles.initial import InitialState
from particles.messages import shown
from particles.plan import Footprint, FramePlan
from particles.scene.limits import MAX_PARTICLES
from particles.scene.model import most, reach

#: Part of the device's global memory the particle state may take (the rest is for the
#: renderer, the driver and other programs).
MEMORY_FRACTION = 0.8
#: Host bytes per initial particle while it is generated (float64 position, velocity,
#: mass and their device-precision copies).
HOST_BYTES_PER_INITIAL_PARTICLE = 160
#: Host bytes per slot the emitter manager keeps (death frame, id, birth time, emitter).
HOST_BYTES_PER_SLOT = 24
#: Host bytes per particle born in a frame while its births are made (shapes, directions,
#: times, colours and the upload copies): measured 700 B at a million births a frame,
#: slots included (tracemalloc's peak over Simulation() and two steps).
HOST_BYTES_PER_BIRTH = 640
#: Host bytes per image sample (a pixel's channel, depth included) held while frames are
#: written, beyond the renderer's own: the frames queued for the writer threads (a few,
#: particles.sinks.sequence) and each writer's encoding. Measured with tracemalloc (the
#: peak over Simulation.run of 12 colour frames of 1024 x 768, less the renderer's
#: footprint): 65 B for 8-bit PNG, 58 for 16-bit PNG, 18 for EXR with depth.
HOST_BYTES_PER_WRITTEN_SAMPLE = 80
#: Largest float32 spacing (scene units) near the scene's coordinates accepted silently.
FLOAT32_SPACING = 1e-4
#: ... and as a fraction of the largest initial displacement per step.
FLOAT32_STEP_FRACTION = 1e-2


def host_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not POSIX: do not guess a limit
        return float("inf")


def check_memory(plan: FramePlan, device, device_name: str, capacity: int,
                 render: Footprint | None = None) -> None:
    """Refuse ``capacity`` slots of ``plan``'s scene if they would not fit ``device``
    (a ``pyopencl.Device``) or this host; with ``render`` (what rendering its frames
    holds, :func:`particles.render.pipeline.render_footprint`), refuse the frames too
    where the slots fit but not beside them, at ``render.resolution``."""
    system = plan.system
    if capacity > MAX_PARTICLES:  # 32-bit counts on the device, whatever the memory
        spec = system.initial_particles
        json_path = "emitters" if capacity > spec.total + 2048 and system.emitters else (
            "initialParticles.particles" if spec.particles else "initialParticles.count")
        raise SceneError(
            f"{shown(system.source or '<scene>')}: {json_path}: the scene needs "
            f"{capacity:,} particle slots, more than the engine counts (32-bit counts); "
            f"expected at most {MAX_PARTICLES:,}.", path=str(system.source),
            json_path=json_path, value=capacity, expected=f"at most {MAX_PARTICLES} slots")
    per_particle = plan.bytes_per_particle
    need = capacity * per_particle
    largest = capacity * 4 * plan.real_bytes
    births = births_per_frame(system)
    host_need = (system.initial_particles.total * HOST_BYTES_PER_INITIAL_PARTICLE
                 + capacity * HOST_BYTES_PER_SLOT + births * HOST_BYTES_PER_BIRTH)
    host_limit = MEMORY_FRACTION * host_memory()
    cpu = bool(device.type & cl_device_type_cpu())
    if cpu:  # a CPU device's buffers live in the same memory as the host's arrays
        host_need += need
    if (need <= MEMORY_FRACTION * device.global_mem_size and largest <= device.max_mem_alloc_size
            and host_need <= host_limit):
        if render is not None:
            _check_render(plan, device, device_name, need, host_need, render, cpu)
        return
    if births * HOST_BYTES_PER_BIRTH > host_limit / 2:
        index = max(range(len(system.emitters)),
                    key=lambda i: most(system.emitters[i].birth_rate))
        raise SceneError(
            f"{shown(system.source or '<scene>')}: emitters[{index}].birthRate: the scene gives "
            f"birth to {births:,.0f} particles a frame, whose making alone needs "
            f"{births * HOST_BYTES_PER_BIRTH / 2**30:.2f} GiB of this host's memory; "
            f"expected at most about {int(host_limit / 2 / HOST_BYTES_PER_BIRTH):,} a frame.",
            path=str(system.source), json_path=f"emitters[{index}].birthRate", value=births,
            expected="fewer births a frame")
    max_n = int(min(MEMORY_FRACTION * device.global_mem_size / per_particle,
                    device.max_mem_alloc_size / (4 * plan.real_bytes),
                    host_limit / (HOST_BYTES_PER_INITIAL_PARTICLE + HOST_BYTES_PER_SLOT)))
    spec = system.initial_particles
    grow = capacity > spec.total + 2048 and system.emitters
    json_path = "emitters" if grow else (
        "initialParticles.particles" if spec.particles else "initialParticles.count")
    raise SceneError(
        f"{shown(system.source or '<scene>')}: {json_path}: the scene needs {capacity:,} particle "
        f"slots ({need / 2**30:.2f} GiB), more than fits on {device_name}; expected at most "
        f"about {max_n:,} particles.",
        path=str(system.source), json_path=json_path, value=capacity,
        expected=f"at most {max_n} particles",
    )


def _check_render(plan: FramePlan, device, device_name: str, need: float, host_need: float,
                  render: Footprint, cpu: bool) -> None:
    """Refuse the frames' buffers (``render``) that do not fit beside the particles' (of
    ``need`` device bytes and ``host_need`` host bytes), naming the resolution that
    would."""
    system = plan.system
    device_limit = MEMORY_FRACTION * device.global_mem_size
    host_limit = MEMORY_FRACTION * host_memory()
    host_render = render.host + (render.device if cpu else 0)
    if (need + render.device <= device_limit and render.largest <= device.max_mem_alloc_size
            and host_need + host_render <= host_limit):
        return
    w, h = system.render.resolution
    # Nearly all of it grows with the pixels: the share that fits says the resolution.
    share = min(max(device_limit - need, 0.0) / max(render.device, 1),
                device.max_mem_alloc_size / max(render.largest, 1),
                max(host_limit - host_need, 0.0) / max(host_render, 1))
    scale = math.sqrt(max(share, 0.0))
    fits = (f"at most about {max(1, int(w * scale)):,} x {max(1, int(h * scale)):,}"
            if scale * min(w, h) >= 1 else "none at all beside the particles")
    raise SceneError(
        f"{shown(system.source or '<scene>')}: render.resolution: frames of {w:,} x {h:,} "
        f"pixels need {render.device / 2**30:.2f} GiB on {device_name} (largest buffer "
        f"{render.largest / 2**30:.2f} GiB, of at most "
        f"{device.max_mem_alloc_size / 2**30:.2f}) and {host_render / 2**30:.2f} GiB of this "
        f"host's memory (the image, its sums, depth, splat grid and FFT, and the frames "
        f"being written), beside the particles' {need / 2**30:.2f} GiB; more than fits "
        f"({device_limit / 2**30:.2f} GiB of the device, {host_limit / 2**30:.2f} GiB of the "
        f"host); expected a resolution of {fits}.",
        path=str(system.source), json_path="render.resolution", value=[w, h],
        expected=f"a resolution of {fits}")


def births_per_frame(system) -> float:
    """The most particles the scene's emitters give birth to in one frame (curves at
    their peak, noise at its widest, the largest burst)."""
    rate = sum(most(e.birth_rate) * (1.0 + most(e.birth_rate_noise)) for e in system.emitters)
    bursts = max((count for e in system.emitters for _, count in e.bursts), default=0)
    return rate + bursts


def cl_device_type_cpu() -> int:
    import pyopencl as cl

    return cl.device_type.CPU


def warn_precision(plan: FramePlan, init: InitialState, timestep: float) -> None:
    """Warn where float32 cannot resolve the scene's motion near its coordinates: where
    the float32 spacing there exceeds FLOAT32_SPACING, or FLOAT32_STEP_FRACTION of the
    largest initial displacement per step (v * dt)."""
    if plan.real_bytes != 4:
        return
    system = plan.system
    points = [init.position.reshape(-1, 3)]
    points += [np.array([[reach(c) for c in e.position]]) for e in system.emitters]
    points += [np.array([[reach(c) for c in f.position]]) for f in system.forces
               if f.kind.has_place]
    far = max(float(np.abs(p).max(initial=0.0)) for p in points)
    spacing = float(np.spacing(np.float32(far)))
    speeds = [float(np.linalg.norm(init.velocity, axis=1).max(initial=0.0))]
    speeds += [reach(e.initial_velocity) + reach(e.initial_velocity_noise)
               for e in system.emitters]
    step = max(speeds) * timestep
    if spacing > FLOAT32_SPACING or (step > 0 and spacing > FLOAT32_STEP_FRACTION * step):
        warnings.warn(
            f"{shown(system.source or '<scene>')}: the scene reaches {far:.3g} from the origin, "
            f"where float32 positions are {spacing:.2g} apart (steps move about {step:.2g}), "
            f"so its motion is lost to rounding; recentre the scene near the origin or set "
            f'"integration": {{"precision": "float64"}}.',
            PrecisionWarning, stacklevel=4,
        )
