"""The scene description layer: frozen, typed objects built from a ``.psys`` file.

Nothing here touches OpenCL. ``particles.scene.loader`` validates a file against the
JSON Schema, fills the original program's defaults and builds these objects; the
runtime (``particles.simulation``) turns them into device buffers and kernels.

Units follow the paper: positions in scene units, time in the integrator's
``timestep`` units, emitter rates and lifetimes in *frames*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

#: Newton's constant as the original program used it.
GRAVITATIONAL_CONSTANT = 6.673e-11

#: Force kernels this version can simulate.
FORCE_KERNELS = ("gravity", "normal", "nbody", "wind", "boids")
#: Integrators this version can run.
INTEGRATORS = ("verlet", "euler", "symplectic-euler", "leapfrog", "rk4")
#: Precisions of the device state and force arithmetic.
PRECISIONS = ("float32", "float64")
#: Render modes of the paper's section 3.5.
RENDER_MODES = ("smooth", "cloudy")
#: Render methods: ``exact`` (tile-binned, every pixel-particle pair), ``splat`` (grid
#: deposit and FFT convolution, approximate), ``auto`` (splat where its error is
#: negligible for 8-bit output, else exact; see :mod:`particles.render_splat`).
RENDER_METHODS = ("auto", "exact", "splat")

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Falloff:
    """Distance falloff of a point force: ``1 / (d + 1) ** strength`` inside ``[min, max]``."""

    strength: float = 0.0
    min: float = 0.0
    max: float = 10000.0


#: Softening laws of gravity and n-body forces.
SOFTENING_LAWS = ("paper", "plummer")


@dataclass(frozen=True)
class Softening:
    """How gravity avoids the singularity at d = 0.

    ``paper``: the original's ``1 / (d + 1)^2``; ``plummer``: ``r / (d^2 + epsilon^2)^(3/2)``,
    true Newtonian gravity for ``epsilon = 0`` (still finite at d = 0: no force there).
    """

    law: str = "paper"
    epsilon: float = 0.0

    @property
    def plummer(self) -> bool:
        return self.law == "plummer"


@dataclass(frozen=True)
class Boids:
    """Weights of the flocking force (cohesion, separation, alignment), all optional in the file."""

    cohesion: float = 0.01
    separation: float = 1.0
    separation_radius: float = 0.1
    alignment: float = 0.125


@dataclass(frozen=True)
class Force:
    """One entry of ``forces``.

    ``position`` is the force's point (``particle.{x,y,z}`` in the file); for ``wind``
    it is also the wind's direction vector, as in the original program; ``nbody`` and
    ``boids`` ignore it.
    """

    kernel: str
    strength: float = 1.0
    noise: float = 0.0
    mass: float = 1.0
    falloff: Falloff = field(default_factory=Falloff)
    position: Vec3 = (0.0, 0.0, 0.0)
    boids: Boids = field(default_factory=Boids)
    softening: Softening = field(default_factory=Softening)

    @property
    def integer_falloff(self) -> int | None:
        """The falloff exponent if it is a small non-negative integer (compiled as products)."""
        s = self.falloff.strength
        if s == int(s) and 0 <= s <= 8:
            return int(s)
        return None


@dataclass(frozen=True)
class Emitter:
    """One entry of ``emitters``: particles born at ``position`` each frame."""

    birth_rate: float = 0.0
    birth_rate_noise: float = 0.0
    lifetime: float = -1.0  # frames; negative means forever
    lifetime_noise: float = 0.0
    initial_velocity: float = 0.0
    initial_velocity_noise: float = 0.0
    emission_angle_start: float = 0.0  # radians, in the xy plane, from +x
    emission_angle_end: float = 2.0 * math.pi
    emission_angle_noise: float = 0.0
    position: Vec3 = (0.0, 0.0, 0.0)
    mass: float = 1.0

    @property
    def mortal(self) -> bool:
        """Whether any particle of this emitter can die."""
        return self.lifetime >= 0.0 or self.lifetime_noise > 0.0


@dataclass(frozen=True)
class ExplicitParticle:
    """A particle given one by one in ``initialParticles.particles``."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    mass: float = 1.0
    fixed: bool = False


@dataclass(frozen=True)
class InitialParticles:
    """Particles present at frame 0.

    Exactly one of three forms: ``count`` random particles in the box ``[box_min, box_max]``
    (the unit cube by default, as in the paper) with mass uniform in ``mass_range``; or
    the explicit list ``particles``.
    """

    count: int = 0
    box_min: Vec3 = (0.0, 0.0, 0.0)
    box_max: Vec3 = (1.0, 1.0, 1.0)
    mass_range: tuple[float, float] = (0.0, 5e7)
    particles: tuple[ExplicitParticle, ...] = ()

    @property
    def total(self) -> int:
        return len(self.particles) if self.particles else self.count


@dataclass(frozen=True)
class Integration:
    """How time advances: ``substeps`` steps of ``timestep`` per frame."""

    kernel: str = "verlet"
    timestep: float = 0.005
    substeps: int = 1
    precision: str = "float32"

    @property
    def frame_dt(self) -> float:
        """Simulated time per frame."""
        return self.timestep * self.substeps


@dataclass(frozen=True)
class Render:
    """The paper's section 3.5 renderer: orthographic onto xy, greyscale."""

    mode: str = "smooth"
    epsilon: float = 0.1
    exposure: float = 1.0
    resolution: tuple[int, int] = (512, 512)  # (width, height) in pixels
    center: tuple[float, float] = (0.0, 0.25)
    width: float = 3.5  # scene units across the image
    method: str = "auto"

    @property
    def pixel_size(self) -> float:
        return self.width / self.resolution[0]


@dataclass(frozen=True)
class System:
    """A whole validated scene, as loaded from one ``.psys`` file."""

    initial_particles: InitialParticles = field(default_factory=InitialParticles)
    forces: tuple[Force, ...] = ()
    emitters: tuple[Emitter, ...] = ()
    integration: Integration = field(default_factory=Integration)
    render: Render = field(default_factory=Render)
    seed: int = 0
    source: Path | None = None

    def forces_of(self, kernel: str) -> tuple[Force, ...]:
        return tuple(f for f in self.forces if f.kernel == kernel)

    @property
    def has_fixed_particles(self) -> bool:
        return any(p.fixed for p in self.initial_particles.particles)

    @property
    def has_mortal_particles(self) -> bool:
        return any(e.mortal for e in self.emitters)
