"""The approximate "splat" rasteriser: grid deposit on the device, FFT convolution on the host.

The exact rasteriser (``kernels/render.cl``) costs particles x disc area; this one costs
particles (a bilinear deposit each, ``kernels/render_splat.cl``) plus two FFTs of a grid
about the image's size, whatever the disc's radius. Its method and error bound are in
the comment at the top of ``kernels/render_splat.cl``; in short, on a grid of spacing
``h = k`` pixels a smooth particle's contribution is off by at most ``0.25 h``
(``k == 1``) or ``0.75 h`` (``k > 1``) times ``exposure`` (measured worst cases over
random sub-cell positions; the proven bound is ``h / sqrt(2)`` per interpolation),
i.e. ``0.25 / R`` of one particle's peak ``exposure * epsilon`` for a disc of ``R``
pixels' radius. Cloudy discs have hard edges, which no grid resolves: a pixel near an
edge can be off by a whole ``exposure`` per particle.

``auto`` therefore takes the splat only for smooth discs, and only where one of two
bounds holds: the disc is at least :data:`AUTO_MIN_RADIUS_PX` pixels in radius, where
the worst case is below 1/256 of a particle's peak (one grey level when a lone
particle's peak is exposed to white), or it is at least :data:`AUTO_ABS_MIN_RADIUS_PX`
pixels and the proven bound ``pixel_size * exposure / sqrt(2)`` is at most
:data:`AUTO_MAX_ABS_ERROR` (a quarter of an 8-bit grey level: the dim, dense scenes
of the paper, whose particles each add a small fraction of a level). Overlapping
particles' errors add up to at most their number times that, and largely cancel in
practice (docs/benchmarks.md). ``k`` is chosen so that the relative bound stays put
(:func:`grid_step`).

Deterministic: the deposit sums integers (bit for bit the same in any order), and the
rest is the same host arithmetic on the same grid.

Cost, measured on the 2-core PoCL box for two-forces (1,048,576 particles) at 1024 x 1024
(73-pixel discs, a 1176^2 grid transformed at 1200^2): deposit 12 - 14 ms, host FFTs
~17 ms (docs/benchmarks.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from particles.errors import DeviceError
from particles.plan import WRITTEN, Footprint, Launch, PlanPart, ProgramBuild, Transfer
from particles.runtime.defines import Define
from particles.runtime.launch import Launcher
from particles.runtime.programs import Runtime, round_up
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import tuned_defines
from particles.scene.model import Render
from particles.scene.modes import MODES

#: ``auto`` renders smooth discs of at least this radius in pixels by splat: with a grid
#: step of one pixel the measured worst error is 0.25 pixel * exposure, 1/256 of a lone
#: particle's peak at 64 pixels.
AUTO_MIN_RADIUS_PX = 64.0
#: ... and, from this radius on (below it the exact renderer is cheap anyway), discs
#: whose proven per-particle bound, pixel_size * exposure / sqrt(2) in output units
#: (1.0 is white), is at most a quarter of one 8-bit grey level.
AUTO_ABS_MIN_RADIUS_PX = 16.0
AUTO_MAX_ABS_ERROR = 0.25 / 255.0
#: Grid steps coarser than a pixel need the bilinear interpolation to pixels, which
#: triples the worst error (0.75 h): a step of k pixels keeps the same 1/256 bound
#: from a radius of 192 k pixels on.
PIXELS_PER_COARSE_STEP = 192.0

#: A particle's four deposit weights sum to exactly 2^30 (SUB^2 in render_splat.cl).
DEPOSIT_ONE = 2.0**30
#: Levels of a tinted particle's weight per channel (TINT_ONE in render_splat.cl): a
#: tinted particle at full weight deposits DEPOSIT_ONE * TINT_ONE.
TINT_ONE = 1023

#: Values below this fraction of (total deposited weight x the kernel's peak) are FFT
#: roundoff (~1e-16 of that times a few log2 N), not light: they are set to zero so
#: that pixels out of every particle's reach stay exactly 0, as in the exact renderer.
_ROUNDOFF = 1e-13

#: The largest grid the splat takes (bytes of its int64 cells): beyond it ``auto`` and
#: ``splat`` fall back to the exact rasteriser. A fixed bound, not the device's largest
#: buffer, so that the choice (and the plan) is the same on every device.
MAX_GRID_BYTES = 2**30
#: Particles per grid copy on CPUs (fewer particles get fewer copies to sum).
PARTICLES_PER_COPY = 4096


def radius_pixels(settings: Render) -> float:
    return settings.epsilon / settings.pixel_size


def choose_splat(settings: Render) -> tuple[str, str]:
    """The rasteriser for ``settings`` (``exact`` or ``splat``), and why: ``render.method``,
    or ``auto``'s choice (see the module docstring), exact wherever the grid would be
    too big (:func:`unfit_reason`) and for a perspective camera (discs of many sizes;
    the loader refuses ``splat`` with one)."""
    if settings.camera is not None and settings.camera.projection == "perspective":
        return "exact", f"render.method is {settings.method}: a perspective camera's discs " \
                        "have many sizes, the splat draws one"
    if settings.particle_sizes or settings.over:
        which = "discs of their own sizes" if settings.particle_sizes else \
            '"over" compositing'
        return "exact", f"render.method is {settings.method}: the emitters' looks need " \
                        f"{which}, the splat draws one disc size, additively"
    method, reason = _choose(settings)
    if method == "splat" and (why := unfit_reason(settings)):
        return "exact", f"{reason}, but {why}"
    return method, reason


def _choose(settings: Render) -> tuple[str, str]:
    if settings.method == "exact":
        return "exact", "render.method is exact"
    if settings.method == "splat":
        return "splat", "render.method is splat"
    radius = radius_pixels(settings)
    mode = MODES[settings.mode]
    if not mode.splat_ok:
        return "exact", f"auto: {mode.splat_reason}"
    if radius >= AUTO_MIN_RADIUS_PX:
        return "splat", (f"auto: the disc radius {radius:.3g} px is at least "
                         f"{AUTO_MIN_RADIUS_PX:g} px")
    bound = absolute_bound(settings)
    if radius >= AUTO_ABS_MIN_RADIUS_PX and bound <= AUTO_MAX_ABS_ERROR:
        return "splat", (f"auto: a particle's error is at most {bound:.2g} (1 is white), "
                         f"under a quarter of an 8-bit grey level")
    return "exact", (
        f"auto: the disc radius {radius:.3g} px is under {AUTO_MIN_RADIUS_PX:g} px and a "
        f"particle's error could reach {bound:.2g} (1 is white), over a quarter of an 8-bit "
        f"grey level"
    )


def absolute_bound(settings: Render) -> float:
    """The proven bound on one smooth particle's error on a one-pixel grid, in output
    units: it moves by at most 1 * exposure per scene unit, and the deposit moves it by
    at most pixel_size / sqrt(2)."""
    return settings.pixel_size * settings.exposure / math.sqrt(2)


def grid_step(radius_px: float) -> int:
    """The grid step in pixels: 1, or coarser where the worst error stays <= 1/256."""
    return max(1, int(radius_px // PIXELS_PER_COARSE_STEP))


def _fft_size(n: int) -> int:
    """The smallest even 2^a 3^b 5^c >= n (pocketfft's fastest sizes: for the 1176-node
    grid of a 1024-pixel image with a 73-pixel disc, the whole convolution from an int64
    grid at 1200 took 28 ms where 1176 = 2^3 3 7^2 took 30 - 33, medians of 11)."""
    m = max(2, n + (n & 1))
    while True:
        r = m
        for p in (2, 3, 5):
            while r % p == 0:
                r //= p
        if r == 1:
            return m
        m += 2


#: Threads for the host FFTs (numpy's release the GIL).
_FFT_THREADS = max(1, min(4, os.cpu_count() or 1))
_pool: ThreadPoolExecutor | None = None


#: Rows per task of the threaded FFT passes: small enough that a task's rows (64 x 1200
#: complex128, 1.2 MB) stay in a core's L2 through its transform, multiply and inverse.
_CHUNK_ROWS = 64


def _parallel(func, rows: int) -> None:
    """``func(r0, r1)`` over ``[0, rows)`` in chunks of :data:`_CHUNK_ROWS`, threaded.

    Every 1-D transform is computed whole by one call, so the split does not change a
    bit of the result."""
    global _pool
    bounds = [(r0, min(rows, r0 + _CHUNK_ROWS)) for r0 in range(0, rows, _CHUNK_ROWS)]
    if _FFT_THREADS == 1 or len(bounds) < 2:
        for r0, r1 in bounds:
            func(r0, r1)
        return
    if _pool is None:
        _pool = ThreadPoolExecutor(_FFT_THREADS, thread_name_prefix="splat-fft")
    for _ in _pool.map(lambda b: func(*b), bounds):
        pass


def _convolve_rows(
    grid: np.ndarray, transform_t: np.ndarray, shape: tuple[int, int], rows: slice
) -> tuple[np.ndarray, float]:
    """``irfft2(rfft2(grid, s=shape) * transform_t.T, s=shape)[rows]``, float64, and the
    grid's sum (from the transform's zero frequency: no pass of its own).

    ``grid`` is int64 ``(gh, gw)``, or float64 rows already zero-padded to ``shape[1]``
    (the device's SPLAT_FLOAT_GRID output), used as it is.

    Every pass runs along contiguous rows (pocketfft's strided column transforms cost
    half as much again as a transpose and a row transform): rfft of the grid's rows,
    transposed; fft, multiply and ifft of each frequency column in one go, while it is
    in cache; then only the output ``rows``, transposed back, irfft'd."""
    ny, nx = shape
    gh, gw = grid.shape
    half = nx // 2 + 1
    if grid.dtype == np.float64 and gw == nx:
        padded = grid
    else:
        padded = np.zeros((gh, nx))
        padded[:, :gw] = grid  # the int64 -> float64 conversion too
    spectrum = np.empty((gh, half), np.complex128)
    _parallel(lambda r0, r1: np.fft.rfft(padded[r0:r1], axis=1, out=spectrum[r0:r1]), gh)
    total = float(spectrum[:, 0].real.sum())
    columns = np.zeros((half, ny), np.complex128)

    def filter_columns(c0: int, c1: int) -> None:
        block = columns[c0:c1]
        block[:, :gh] = spectrum[:, c0:c1].T
        np.fft.fft(block, axis=1, out=block)
        block *= transform_t[c0:c1]
        np.fft.ifft(block, axis=1, out=block)

    _parallel(filter_columns, half)
    first, count = rows.start, rows.stop - rows.start
    back = np.empty((count, half), np.complex128)
    out = np.empty((count, nx))

    def inverse_rows(r0: int, r1: int) -> None:
        back[r0:r1] = columns[:, first + r0 : first + r1].T
        np.fft.irfft(back[r0:r1], n=nx, axis=1, out=out[r0:r1])

    _parallel(inverse_rows, count)
    return out, total


def grid_layout(settings: Render) -> tuple[int, int, int, int]:
    """The grid step ``k`` in pixels, the margin in nodes, and the grid's width and height."""
    w, h = settings.resolution
    radius_px = radius_pixels(settings)
    k = grid_step(radius_px)
    # The kernel's reach (radius / k nodes) plus the deposit's cell and the
    # interpolation's, so that every particle that can reach a pixel is deposited and
    # the convolution never wraps (see SplatRenderer._kernel_transform).
    margin = math.ceil(radius_px / k) + 2
    return k, margin, (w - 1) // k + 1 + 2 * margin, (h - 1) // k + 1 + 2 * margin


def unfit_reason(settings: Render) -> str | None:
    """Why the splat cannot render ``settings`` (its grid too big), or None."""
    _, _, gw, gh = grid_layout(settings)
    if gw * gh >= 2**31 or gw * gh * 8 > MAX_GRID_BYTES:
        return (f"a {gw} x {gh} splat grid does not fit the splat's limit of "
                f"{MAX_GRID_BYTES // 2**20} MiB")
    return None


@dataclass(frozen=True)
class SplatLayout:
    """How the deposit runs on a device (the same for the plan and for the run)."""

    atomic: bool  # 64-bit atomics into one grid (GPUs), else one grid per core
    max_copies: int
    float_grid: bool  # the device sums into the FFT's float64 rows (fp64 devices)

    @classmethod
    def of(cls, settings: Render, traits: DeviceTraits, planes: int = 1,
           atomic: bool | None = None) -> SplatLayout:
        """The device's layout (``atomic`` given: that deposit, whatever the device)."""
        _, _, gw, gh = grid_layout(settings)
        if atomic is None:
            atomic = not traits.is_cpu and traits.int64_atomics
        by_memory = max(1, traits.max_alloc_bytes // (gw * gh * 8 * planes))
        copies = 1 if atomic else max(1, min(traits.compute_units, by_memory))
        return cls(atomic, copies, traits.fp64)

    def copies(self, count: int) -> int:
        return 1 if self.atomic else max(1, min(self.max_copies, -(-count // PARTICLES_PER_COPY)))


def program_defines(precision: Mapping[str, Define], layout: SplatLayout,
                    tint_channels: int = 0) -> dict[str, Define]:
    """render_splat.cl's defines (before the device's choices): the plan's
    (:meth:`SplatRasteriser.plan_part`), and a forced deposit's. ``precision``: the
    scene's precision define (:func:`particles.render.pipeline.rasteriser_precision`)."""
    defines: dict[str, Define] = dict(precision)
    if tint_channels:
        defines["TINT_CHANNELS"] = tint_channels
    if layout.atomic:
        defines["DEPOSIT_ATOMIC"] = True
    if layout.float_grid:
        defines["SPLAT_FLOAT_GRID"] = True
    return defines


class SplatRasteriser:
    """The splat rasteriser over a screen buffer (the module docstring has the method).

    ``defines``: render_splat.cl's program as the frame plan holds it (:meth:`plan_part`),
    which the rasteriser builds; ``precision`` is the scene's precision define, for a
    program the plan does not hold (none given, or ``deposit_atomic``).
    ``deposit_atomic`` forces the deposit into one grid by 64-bit atomics (True) or into
    a grid per core (False) instead of the device's choice; the image is the same bits.
    """

    method = "splat"
    source = "render_splat.cl"

    def __init__(self, runtime: Runtime, launcher: Launcher, settings: Render, real: np.dtype,
                 precision: Mapping[str, Define], *,
                 defines: Mapping[str, Define] | None = None, tint_channels: int = 0,
                 deposit_atomic: bool | None = None, **ignored) -> None:
        self.runtime = runtime
        #: Weights per channel from the tint pass (0: none), and the image's planes.
        self.tint_channels = tint_channels
        self.channels = 3 if tint_channels == 3 else 1
        self.deposit_one = DEPOSIT_ONE * (TINT_ONE if tint_channels else 1)
        self.launcher = launcher
        self.settings = settings
        self.real = real
        st = settings
        self.width, self.height = st.resolution
        self.radius_px = radius_pixels(st)
        self.k, self.margin, self.gw, self.gh = grid_layout(st)
        self.cells = self.gw * self.gh
        if self.cells * 8 * self.channels > runtime.device.max_mem_alloc_size:
            raise DeviceError(f"{runtime.device_name} cannot hold a {self.gw} x {self.gh} "
                              f"splat grid ({self.cells * 8 * self.channels:,} bytes in one "
                              "buffer)")
        self.fft_shape = (_fft_size(self.gh), _fft_size(self.gw))
        layout = SplatLayout.of(st, runtime.traits, self.channels, deposit_atomic)
        self.atomic = layout.atomic
        self.max_copies = layout.max_copies
        self.float_grid = layout.float_grid
        if defines is None or deposit_atomic is not None:
            defines = runtime.tuned(self.source, program_defines(precision, layout,
                                                                 tint_channels))
        #: render_splat.cl's defines as built (the device's choices included).
        self.defines = dict(defines)
        self._grids: cl.Buffer | None = None
        self._grid_copies = 0
        # Per particle, its cell and weights (locate's output, scatter's input).
        self._located: cl.Buffer | None = None
        self._located_slots = 0
        self._tints: cl.Buffer | None = None
        self._nonfinite = cl.Buffer(runtime.context, cl.mem_flags.READ_WRITE,
                                    4 * self.max_copies)
        self._kernels: dict[str, cl.Kernel] | None = None
        #: Particles per work item of ``locate`` (LANES, kernels/lanes.h), as built.
        self._locate_lanes = 1
        self._float: cl.Buffer | None = None
        self._transform: np.ndarray | None = None

    @classmethod
    def plan_part(cls, settings: Render, traits: DeviceTraits,
                  precision: Mapping[str, Define], tint_channels: int = 0) -> PlanPart:
        planes = 3 if tint_channels == 3 else 1
        layout = SplatLayout.of(settings, traits, planes)
        _, _, gw, gh = grid_layout(settings)
        gh *= planes  # the channels' planes stack like rows
        source = cls.source
        defines = tuned_defines(traits, source, program_defines(precision, layout,
                                                                tint_channels))
        deposit = ("slots in use, one per work item, 64-bit atomic adds into one grid"
                   if layout.atomic else
                   f"one work item per grid copy (up to {layout.max_copies}, one per core; one "
                   f"per {PARTICLES_PER_COPY} particles)")
        launches = [Launch("locate", source, WRITTEN, "slots in use (cell and weights)"),
                    Launch("scatter", source, WRITTEN, deposit)]
        if layout.float_grid:
            launches.append(Launch("sum_copies", source, WRITTEN,
                                   f"{gw}x{gh} grid nodes, into the FFT's float64 rows"))
        elif not layout.atomic:
            launches.append(Launch("sum_copies", source, WRITTEN, f"{gw * gh:,} grid nodes",
                                   condition=f"only with more than {PARTICLES_PER_COPY} "
                                             "particles (more than one copy)"))
        pitch = _fft_size(gw)
        grid_bytes = gh * pitch * 8 if layout.float_grid else gh * gw * 8
        what = (f"splat grid ({gh} rows of {pitch} float64, zero-padded for the FFT)"
                if layout.float_grid else f"splat grid ({gw}x{gh} int64)")
        transfers = (
            Transfer(what, "device->host", grid_bytes, WRITTEN,
                     "convolved by FFT on the host"),
            Transfer(f"non-finite counts ({layout.max_copies} x 4 B)", "device->host",
                     4 * layout.max_copies, WRITTEN),
        )
        return PlanPart((ProgramBuild(source, defines, "on the first written frame"),),
                        tuple(launches), transfers)

    @classmethod
    def footprint(cls, settings: Render, traits: DeviceTraits, real_bytes: int,
                  tint_channels: int = 0, capacity: int = 0) -> Footprint:
        """What the splat holds for ``capacity`` slots: its grid copies (and the FFT's
        float64 rows), each slot's cell and weights; on the host, the grid it downloads
        and, for one plane at a time, every array of the FFT convolution
        (:func:`_convolve_rows`: the padded grid, its spectrum, the frequency columns,
        the rows transformed back), the kernel's transform, and the image."""
        planes = 3 if tint_channels == 3 else 1
        layout = SplatLayout.of(settings, traits, planes)
        k, _, gw, gh = grid_layout(settings)
        ny, nx = _fft_size(gh), _fft_size(gw)
        half = nx // 2 + 1
        w, h = settings.resolution
        rows = (h - 1) // k + 2
        grids = layout.max_copies * gw * gh * planes * 8
        slots = [8 * capacity] + ([4 * capacity] if tint_channels else [])
        floats = [gh * planes * nx * 8] if layout.float_grid else []
        download = gh * planes * (nx if layout.float_grid else 2 * gw) * 8
        convolution = (gh * nx * 8 + gh * half * 16 + half * ny * 16 + rows * half * 16
                       + rows * nx * 8 + (rows * w + h * w) * 8)
        transform = half * ny * 8 + ny * nx * 8 + ny * half * 16
        image = h * w * 4 * planes * (2 if planes > 1 else 1)
        return Footprint.buffers(grids, *slots, *floats, 4 * layout.max_copies,
                                 host=download + convolution + transform + image)

    # -- device ---------------------------------------------------------------------

    def _kernel(self, name: str) -> cl.Kernel:
        if self._kernels is None:
            # The launches use the LANES these defines name: the program is built with
            # them as they are (the environment may change in between).
            self._locate_lanes = int(self.defines.get("LANES", 1))
            self._kernels = {n: self.runtime.kernel(self.source, self.defines, n)
                             for n in ("locate", "scatter", "sum_copies")}
        return self._kernels[name]

    def deposit(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None = None
                ) -> tuple[np.ndarray, int]:
        """The grid in units of 1 / :attr:`deposit_one` particles, and the non-finite
        count: float64 rows zero-padded to the FFT's width ``(planes * gh,
        fft_shape[1])`` where the device has fp64 (:attr:`float_grid`), else int64
        ``(planes * gh, gw)``; one plane of ``gh`` rows per channel."""
        if self.tint_channels and tint is None:
            raise ValueError("this rasteriser weighs particles by the tint pass: pass tint")
        launcher = self.launcher
        real = self.real.type
        planes = self.channels
        copy_cells = self.cells * planes
        copies = SplatLayout(self.atomic, self.max_copies, self.float_grid).copies(count)
        if self._grids is None or copies > self._grid_copies:
            self._grid_copies = copies
            self._grids = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                    copies * copy_cells * 8)
        if self._located is None or count > self._located_slots:
            self._located_slots = max(count, 2 * self._located_slots)
            self._located = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                      8 * self._located_slots)
            if self.tint_channels:
                self._tints = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                        4 * self._located_slots)
        launcher.fill(self._grids, np.int64(0), copies * copy_cells * 8)
        launcher.fill(self._nonfinite, np.uint32(0), 4 * self.max_copies)
        locate = self._kernel("locate")
        launcher.launch("locate", locate, -(-count // self._locate_lanes),
                        screen, np.uint32(count), real(1.0 / self.k), real(self.margin),
                        np.int32(self.gw), np.int32(self.gh), self._located,
                        tint if self.tint_channels else None, self._tints)
        scatter_args = (self._located, np.uint32(count))
        tail = (np.int32(self.gw), np.uint32(copy_cells), self._grids, self._nonfinite,
                self._tints)
        if self.atomic:
            launcher.launch("scatter", self._kernel("scatter"), count, *scatter_args,
                            np.uint32(1), *tail)
        else:
            # One work-group (a core) per copy, each streaming its range of particles.
            per_item = -(-count // copies)
            launcher.launch_shaped("scatter", self._kernel("scatter"), (copies,), (1,),
                                   *scatter_args, np.uint32(per_item), *tail)
        wg = self.runtime.work_group_size
        if self.float_grid:
            pitch = self.fft_shape[1]
            rows = self.gh * planes
            if self._float is None:
                self._float = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                        rows * pitch * 8)
                # Columns gw..pitch stay zero: sum_copies writes only columns < gw.
                launcher.fill(self._float, np.float64(0), rows * pitch * 8)
            # One work item per node (its channels interleaved), writing each channel's
            # plane of rows (render_splat.cl).
            launcher.launch_shaped(
                "sum_copies", self._kernel("sum_copies"), (round_up(self.gw, wg), self.gh),
                (wg, 1), self._grids, np.uint32(copies), np.uint32(copy_cells),
                np.uint32(self.gw), np.uint32(pitch), self._float)
            grid = np.empty((rows, pitch), np.float64)
            launcher.download(grid, self._float, blocking=False)
        else:
            if copies > 1:
                launcher.launch("sum_copies", self._kernel("sum_copies"), copy_cells,
                                self._grids, np.uint32(copies), np.uint32(copy_cells))
            grid = np.empty((self.gh, self.gw, planes), np.int64)
            launcher.download(grid, self._grids, blocking=False)
        bad = np.empty(self.max_copies, np.uint32)
        launcher.download(bad, self._nonfinite)
        if grid.ndim == 3:  # int64 nodes with their channels interleaved: planes of rows
            grid = np.ascontiguousarray(grid.transpose(2, 0, 1)).reshape(planes * self.gh,
                                                                         self.gw)
        return grid, int(bad.sum(dtype=np.int64))

    # -- host -----------------------------------------------------------------------

    def kernel_samples(self) -> np.ndarray:
        """The mode's kernel times exposure at node offsets ``(-r..r)^2``, float64."""
        st = self.settings
        r = int(self.radius_px // self.k)
        o = np.arange(-r, r + 1, dtype=np.float64)
        d = np.hypot(o[None, :], o[:, None]) * (self.k * st.pixel_size)
        if st.mode == "smooth":
            return np.where(d < st.epsilon, st.exposure * (st.epsilon - d), 0.0)
        return np.where(d < st.epsilon, st.exposure, 0.0)

    def _kernel_transform(self) -> np.ndarray:
        """rfft2 of the kernel samples wrapped onto the FFT grid, scaled from deposit units,
        transposed (frequency columns as rows, as :func:`_convolve_rows` takes it).

        No zero padding beyond the grid is needed: the outputs kept are the nodes at
        least ``margin > r`` nodes inside the grid, and the sources within ``r`` of
        those lie inside it, so no kept output wraps around."""
        if self._transform is None:
            samples = self.kernel_samples()
            r = samples.shape[0] // 2
            ny, nx = self.fft_shape
            wrapped = np.zeros((ny, nx))
            idx_y = np.arange(-r, r + 1) % ny
            idx_x = np.arange(-r, r + 1) % nx
            wrapped[np.ix_(idx_y, idx_x)] = samples
            # The kernel is even in both axes, so its transform is real (to roundoff):
            # multiplying by a real array is cheaper.
            self._transform = np.ascontiguousarray(
                (np.fft.rfft2(wrapped).real / self.deposit_one).T)
            self._peak = float(samples.max(initial=0.0))
        return self._transform

    def convolve(self, grid: np.ndarray) -> np.ndarray:
        """The float32 image from a deposited grid (steps 2 and 3 of the method), one
        plane per channel: (h, w), or (h, w, 3) for colour."""
        if self.channels == 1:
            return self._convolve_plane(grid)
        return np.stack([self._convolve_plane(grid[c * self.gh:(c + 1) * self.gh])
                         for c in range(self.channels)], axis=2)

    def _convolve_plane(self, grid: np.ndarray) -> np.ndarray:
        transform = self._kernel_transform()
        ny, nx = self.fft_shape
        p, k = self.margin, self.k
        w, h = self.width, self.height
        # Only the rows of nodes the pixels are read from come back from the FFT.
        rows = slice(p, p + (h - 1) // k + 2)
        conv, total = _convolve_rows(grid, transform, (ny, nx), rows)
        if k == 1:
            image = conv[:h, p : p + w]
        else:
            # Pixel c lies at node p + c / k: between nodes p + c // k and the next, at
            # the fraction (c % k) / k. Columns first, then rows.
            cols, pixel_rows = np.arange(w), np.arange(h)
            c0, fc = p + cols // k, (cols % k) / k
            r0, fr = pixel_rows // k, (pixel_rows % k) / k
            t = conv[:, c0] * (1 - fc) + conv[:, c0 + 1] * fc
            image = t[r0] * (1 - fr)[:, None] + t[r0 + 1] * fr[:, None]
        out = image.astype(np.float32)
        out[out <= _ROUNDOFF * total / self.deposit_one * self._peak] = 0.0
        return out

    def blank(self) -> np.ndarray:
        shape = (self.height, self.width) if self.channels == 1 else (
            self.height, self.width, self.channels)
        return np.zeros(shape, np.float32)

    def rasterise(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None = None
                  ) -> tuple[np.ndarray, int]:
        """The float32 image and the count of live particles with a non-finite position."""
        grid, nonfinite = self.deposit(screen, count, tint)
        return self.convolve(grid), nonfinite
