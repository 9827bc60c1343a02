"""The paper's section 3.5 renderer on the device: particles to a greyscale image.

The model (orthographic onto xy, ``cloudy`` adds ``exposure`` per particle within
``epsilon`` of a pixel centre, ``smooth`` adds ``exposure * (epsilon - d)``) is
documented in ``kernels/render.cl``; :mod:`particles.reference.render` evaluates it
directly for the tests.

Work per frame, all on the device except two small reads:

1. ``bin_particles`` counts, per tile (16 x 16 pixels; 32 x 32 for large discs on
   CPUs), the particles whose disc reaches the tile, and the live particles with a
   non-finite x or y; the host reads these few thousand counts and scans them into
   list offsets;
2. ``bin_particles`` again fills the per-tile particle lists;
3. ``gather`` (one work-group per tile) sums each pixel's hits over its tile's list
   into a 64-bit fixed-point accumulator;
4. ``finish`` converts the accumulator to float32 once; only that image comes back.

The lists are bounded (64 MiB by default). When a frame's particles touch more tile
slots than that, they are rendered in chunks of consecutive particles, each chunk
adding into the same device accumulator; fixed-point addition being associative, a
chunked frame is bit for bit the unchunked one.

That is ``render.method`` ``exact``. With ``splat`` (or ``auto`` choosing it for wide
smooth discs) :class:`Renderer` hands the frame to
:class:`particles.render_splat.SplatRenderer` instead: an approximate, deterministic
grid deposit and FFT convolution whose cost does not grow with the disc's area.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from particles.errors import DeviceError, SceneError
from particles.render_splat import SplatRenderer, choose_method, unfit_reason
from particles.runtime.programs import Define, Runtime
from particles.scene.model import RENDER_METHODS, RENDER_MODES, Render

#: Default bound on the per-tile lists: 64 MiB (8M float32 (x, y) entries).
DEFAULT_LIST_BUDGET_BYTES = 64 * 2**20

#: The fixed-point unit of one full-weight contribution (FIXED_ONE in render.cl): a
#: smooth hit adds round(weight * 2^30) for its weight (epsilon - d) / epsilon in [0, 1];
#: a cloudy hit adds 1.
FIXED_ONE = {"smooth": 2.0**30, "cloudy": 1.0}

#: Tile edges tried from the largest; a tile is one gather work-group.
_TILE_SIZES = (32, 16, 8, 4, 2, 1)
#: Pixels of a row per gather work item (the OpenCL vector widths).
_PIXEL_VECS = (1, 2, 4, 8, 16)

#: Work items of the one-per-particle and one-per-pixel kernels are launched in
#: multiples of this (the kernels guard the excess), so that an odd count does not
#: force the implementation into work-groups of one.
_LAUNCH_MULTIPLE = 64

_INDEX = np.dtype(np.uint32)


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    ``image`` is the float32 luminance, shape ``(height, width)``, row 0 at the top,
    before any clipping; ``nonfinite`` counts the live particles whose x or y was not
    finite (they are skipped, never drawn).
    """

    image: np.ndarray
    nonfinite: int


def _round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def _check_settings(settings: Render) -> None:
    """Refuse views the kernels cannot represent (they would divide by zero)."""
    w, h = settings.resolution
    for key, allowed in (("mode", RENDER_MODES), ("method", RENDER_METHODS)):
        value = getattr(settings, key)
        if value not in allowed:
            raise SceneError(
                f"unknown render {key} {value!r}",
                json_path=f"render.{key}",
                value=value,
                expected=" or ".join(allowed),
            )
    if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
        raise SceneError(
            f"render resolution must be two positive integers, got {settings.resolution!r}",
            json_path="render.resolution",
            value=settings.resolution,
            expected="[width, height] with both > 0",
        )
    for name, value, positive in (
        ("epsilon", settings.epsilon, True),
        ("width", settings.width, True),
        ("exposure", settings.exposure, False),
        ("center[0]", settings.center[0], False),
        ("center[1]", settings.center[1], False),
    ):
        if not math.isfinite(value) or (positive and value <= 0):
            raise SceneError(
                f"render.{name} must be a finite{' positive' if positive else ''} number, "
                f"got {value!r}",
                json_path=f"render.{name}",
                value=value,
                expected="a finite number > 0" if positive else "a finite number",
            )


class Renderer:
    """Renders device-resident particle positions with one scene's :class:`Render` settings.

    ``defines`` are the simulation's shared program defines (``PRECISION_DOUBLE``,
    ``HAS_LIFETIME``, ...); the renderer adds its own (mode, tile size, pixels per work
    item). Device buffers are allocated once per renderer and grown geometrically,
    never per frame.
    ``list_budget_bytes`` bounds the tile lists (a chunked render is exact, only
    slower); ``tile_size`` forces a tile edge (else the largest the device runs) and
    ``pixel_vector`` the pixels per gather work item (else 16 on CPUs, 1 elsewhere);
    neither changes the image, bit for bit.
    ``method`` is ``exact`` or ``splat`` (``settings.method``, or what ``auto`` chose:
    :func:`particles.render_splat.choose_method`), ``method_reason`` says why; a splat
    renderer has none of the exact renderer's tile attributes.
    """

    def __init__(
        self,
        runtime: Runtime,
        settings: Render,
        defines: Mapping[str, Define] | None = None,
        *,
        list_budget_bytes: int = DEFAULT_LIST_BUDGET_BYTES,
        tile_size: int | None = None,
        pixel_vector: int | None = None,
    ) -> None:
        _check_settings(settings)
        self.runtime = runtime
        self.settings = settings
        self.defines: dict[str, Define] = dict(defines or {})
        # A define is set unless absent or False (see runtime.programs.format_define).
        double = self.defines.get("PRECISION_DOUBLE", False) is not False
        self.real = np.dtype(np.float64 if double else np.float32)
        self.width, self.height = settings.resolution
        # Every quantity handed to the kernels must survive the cast to `real`
        # (float32 unless PRECISION_DOUBLE): a 1e-40 epsilon would become 0 there.
        s = settings.width / self.width
        for name, value in (
            ("epsilon", settings.epsilon), ("1 / epsilon", 1.0 / settings.epsilon),
            ("pixel size", s), ("1 / pixel size", 1.0 / s),
        ):
            with np.errstate(over="ignore"):
                as_real = self.real.type(value)
            if not (np.isfinite(as_real) and as_real > 0):
                raise SceneError(
                    f"render {name} {value!r} is out of range for {self.real.name} kernels",
                    json_path="render",
                    value=value,
                    expected=f"a value representable in {self.real.name}",
                )
        self.pixels = self.width * self.height
        self._upload: cl.Buffer | None = None
        self._upload_bytes = 0
        self.chunks_last_frame = 0
        # exact or splat, and why (settings.method, or auto's choice: see render_splat).
        self.method, self.method_reason = choose_method(settings)
        self._splat: SplatRenderer | None = None
        if self.method == "splat" and (why := unfit_reason(settings, runtime.device)):
            self.method, self.method_reason = "exact", f"{self.method_reason}, but {why}"
        if self.method == "splat":
            self._splat = SplatRenderer(runtime, settings, self.defines, self.real)
            return
        self._kernel_cache: dict[bool, dict[str, cl.Kernel]] = {}
        self.tile_size, self.pixel_vector = self._choose_layout(tile_size, pixel_vector)
        self.tiles_x = -(-self.width // self.tile_size)
        self.tiles_y = -(-self.height // self.tile_size)
        self.tiles = self.tiles_x * self.tiles_y
        # A list entry is a particle's (x, y) relative to the view centre (see
        # bin_particles in render.cl for why not its index).
        self._entry_bytes = 2 * self.real.itemsize
        # One particle touches at most every tile once, so a list of `tiles` entries
        # always fits a chunk of one particle: the chunk loop always makes progress.
        # Offsets are uint32, hence the last bound.
        max_entries = runtime.device.max_mem_alloc_size // self._entry_bytes
        budget_entries = list_budget_bytes // self._entry_bytes
        self.list_capacity = max(min(budget_entries, max_entries, 2**32 - 1), self.tiles)

        ctx = runtime.context
        mf = cl.mem_flags
        self._accum = cl.Buffer(ctx, mf.READ_WRITE, self.pixels * 8)
        self._image = cl.Buffer(ctx, mf.WRITE_ONLY, self.pixels * 4)
        # tile_counts has one extra slot at the end: the non-finite counter.
        self._counts = cl.Buffer(ctx, mf.READ_WRITE, (self.tiles + 1) * _INDEX.itemsize)
        self._cursor = cl.Buffer(ctx, mf.READ_WRITE, self.tiles * _INDEX.itemsize)
        self._offsets = cl.Buffer(ctx, mf.READ_ONLY, self.tiles * _INDEX.itemsize)
        self._list: cl.Buffer | None = None
        self._list_entries = 0
        # Particles per chunk that last fitted the budget; carried between frames so a
        # steady scene does not re-count an oversized first chunk every frame.
        self._chunk_hint: int | None = None
        self.chunks_last_frame = 0

    # -- programs -------------------------------------------------------------------

    def _renderer_defines(self, tile: int, vec: int, lifetime: bool) -> dict[str, Define]:
        defines = dict(self.defines)
        if not lifetime:
            defines.pop("HAS_LIFETIME", None)
        defines.pop("RENDER_SMOOTH", None)
        defines.pop("RENDER_CLOUDY", None)
        defines["RENDER_SMOOTH" if self.settings.mode == "smooth" else "RENDER_CLOUDY"] = True
        defines["TILE_SIZE"] = tile
        defines["PIXEL_VEC"] = vec
        return defines

    def _kernels(self, lifetime: bool) -> dict[str, cl.Kernel]:
        """This renderer's kernels, created once (each retrieval makes a new object)."""
        if lifetime not in self._kernel_cache:
            program = self.runtime.program(
                "render.cl", self._renderer_defines(self.tile_size, self.pixel_vector, lifetime)
            )
            self._kernel_cache[lifetime] = {
                name: cl.Kernel(program, name) for name in ("bin_particles", "gather", "finish")
            }
        return self._kernel_cache[lifetime]

    def _choose_layout(self, tile: int | None, vec: int | None) -> tuple[int, int]:
        """The tile edge and pixels per gather work item, checked against the device.

        CPU devices get 16 pixels per work item (explicit SIMD vectors), others 1.
        Tiles are 16 pixels, or 32 on the vector path for discs over 64 pixels in
        radius: there the binning (an atomic append per particle per tile touched)
        costs more than the rows a bigger tile makes gather skip (measured on PoCL).
        Smaller tiles are the fallback for devices with small work-groups.
        """
        device = self.runtime.device
        if vec is None:
            vec = 16 if device.type & cl.device_type.CPU else 1
        if vec not in _PIXEL_VECS:
            raise ValueError(f"pixel_vector must be one of {_PIXEL_VECS}, got {vec!r}")
        if tile is not None and tile not in _TILE_SIZES:
            raise ValueError(f"tile_size must be one of {_TILE_SIZES}, got {tile!r}")
        if tile is not None:
            candidates: tuple[int, ...] = (tile,)
        elif vec >= 16 and self.settings.epsilon / self.settings.pixel_size > 64:
            candidates = _TILE_SIZES
        else:
            candidates = _TILE_SIZES[1:]
        for t in candidates:
            v = min(vec, t)
            group = (t // v) * t
            if group > device.max_work_group_size:
                continue
            program = self.runtime.program(
                "render.cl", self._renderer_defines(t, v, self._has_lifetime)
            )
            limit = cl.Kernel(program, "gather").get_work_group_info(
                cl.kernel_work_group_info.WORK_GROUP_SIZE, device
            )
            if group <= limit:
                return t, v
        raise DeviceError(
            f"{self.runtime.device_name} cannot run a render tile of {candidates[-1]} pixels"
        )

    @property
    def _has_lifetime(self) -> bool:
        return self.defines.get("HAS_LIFETIME", False) is not False

    # -- rendering ------------------------------------------------------------------

    def render(
        self,
        particle_pos: cl.Buffer,
        count: int,
        particle_death: cl.Buffer | None = None,
        frame: int = 0,
    ) -> RenderResult:
        """Render ``count`` slots of ``particle_pos`` (device ``real4``) to an image.

        With ``HAS_LIFETIME`` among the defines, ``particle_death`` (device int32) is
        required and a slot is drawn iff ``death < 0 or frame < death``.
        """
        if count > 0:
            if particle_pos.size < count * 4 * self.real.itemsize:
                raise ValueError(
                    f"particle_pos holds {particle_pos.size} bytes, fewer than {count} "
                    f"{self.real.name} real4 slots"
                )
            if self._has_lifetime:
                if particle_death is None:
                    raise ValueError(
                        "HAS_LIFETIME is defined: render() needs the particle_death buffer"
                    )
                if particle_death.size < count * 4:
                    raise ValueError(
                        f"particle_death holds {particle_death.size} bytes, fewer than "
                        f"{count} int32 slots"
                    )
        return self._render(particle_pos, count, particle_death, frame, self._has_lifetime)

    def render_positions(self, positions: np.ndarray) -> np.ndarray:
        """Upload host positions ``(n, 3)`` (or ``(n, 2)``; z is ignored) and render them.

        Every row is drawn (no lifetimes); returns the float32 image.
        """
        return self.render_positions_result(positions).image

    def render_positions_result(self, positions: np.ndarray) -> RenderResult:
        """:meth:`render_positions` with the non-finite count."""
        pts = np.asarray(positions)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3, 4):
            raise ValueError(f"positions must have shape (n, 3), got {pts.shape}")
        n = pts.shape[0]
        if n == 0:
            return RenderResult(np.zeros((self.height, self.width), np.float32), 0)
        packed = np.zeros((n, 4), self.real)
        packed[:, : min(pts.shape[1], 3)] = pts[:, :3]
        if packed.nbytes > self._upload_bytes:
            self._upload_bytes = max(packed.nbytes, 2 * self._upload_bytes)
            self._upload = cl.Buffer(
                self.runtime.context, cl.mem_flags.READ_ONLY, self._upload_bytes
            )
        assert self._upload is not None
        cl.enqueue_copy(self.runtime.queue, self._upload, packed, is_blocking=True)
        return self._render(self._upload, n, None, 0, lifetime=False)

    def _render(
        self,
        pos: cl.Buffer,
        count: int,
        death: cl.Buffer | None,
        frame: int,
        lifetime: bool,
    ) -> RenderResult:
        self.chunks_last_frame = 0
        if count <= 0:
            return RenderResult(np.zeros((self.height, self.width), np.float32), 0)
        if count >= 2**32:
            raise ValueError(f"at most 2**32 - 1 particle slots can be rendered, got {count}")
        if self._splat is not None:
            image, nonfinite = self._splat.render(pos, count, death, frame, lifetime)
            return RenderResult(image, nonfinite)
        queue = self.runtime.queue
        kernels = self._kernels(lifetime)
        st = self.settings
        real = self.real.type
        s = st.width / self.width
        inv_s = 1.0 / s
        radius_px = st.epsilon * inv_s
        # Padding: see bin_particles in render.cl (may add a tile, never miss one).
        rad = radius_px + 0.5 + 1e-5 * radius_px
        cx, cy = st.center
        t, v = self.tile_size, self.pixel_vector

        cl.enqueue_fill_buffer(queue, self._accum, np.int64(0), 0, self.pixels * 8)
        bin_kernel = kernels["bin_particles"]
        gather = kernels["gather"]
        nonfinite = 0
        counts = np.empty(self.tiles + 1, _INDEX)
        offsets = np.empty(self.tiles, _INDEX)
        start = 0
        chunk = min(self._chunk_hint or count, count)
        while start < count:
            n = min(chunk, count - start)
            bin_args = (
                pos, death, np.int32(frame), np.uint32(start), np.uint32(n),
                real(cx), real(cy), real(inv_s), real(rad),
                np.int32(self.width), np.int32(self.height),
                np.int32(self.tiles_x), np.int32(self.tiles),
            )
            cl.enqueue_fill_buffer(
                queue, self._counts, np.uint32(0), 0, (self.tiles + 1) * _INDEX.itemsize
            )
            bin_kernel(
                queue, (_round_up(n, _LAUNCH_MULTIPLE),), None,
                *bin_args, np.int32(0), self._counts, None, None, None,
            )
            cl.enqueue_copy(queue, counts, self._counts, is_blocking=True)
            total = int(counts[: self.tiles].sum(dtype=np.int64))
            if total > self.list_capacity and n > 1:
                # Too many entries for the budget: retry fewer particles, aiming at 90 %
                # of the budget (the particles of a chunk need not be spread evenly).
                chunk = max(1, min(n - 1, int(n * 0.9 * self.list_capacity / total)))
                continue
            nonfinite += int(counts[self.tiles])
            self.chunks_last_frame += 1
            if total > 0:
                np.cumsum(counts[: self.tiles - 1], out=offsets[1:])
                offsets[0] = 0
                cl.enqueue_copy(queue, self._offsets, offsets, is_blocking=True)
                tile_list = self._ensure_list(total)
                cl.enqueue_fill_buffer(
                    queue, self._cursor, np.uint32(0), 0, self.tiles * _INDEX.itemsize
                )
                bin_kernel(
                    queue, (_round_up(n, _LAUNCH_MULTIPLE),), None,
                    *bin_args, np.int32(1), self._counts, self._cursor, self._offsets, tile_list,
                )
                gather(
                    queue, (self.tiles_x * (t // v), self.tiles_y * t), (t // v, t),
                    self._counts, self._cursor, self._offsets, tile_list,
                    real(s), real(st.epsilon), real(1.0 / st.epsilon),
                    np.int32(self.width), np.int32(self.height), np.int32(self.tiles_x),
                    self._accum,
                )
            start += n
            # Grow the chunk again when this one used under half the budget.
            if total * 2 < self.list_capacity and n == chunk:
                chunk = min(2 * chunk, count)
        self._chunk_hint = chunk if chunk < count else None

        if st.mode == "smooth":
            scale = st.exposure * st.epsilon / FIXED_ONE["smooth"]
        else:
            scale = st.exposure / FIXED_ONE["cloudy"]
        kernels["finish"](
            queue, (_round_up(self.pixels, _LAUNCH_MULTIPLE),), None,
            self._accum, real(scale), np.uint32(self.pixels), self._image,
        )
        image = np.empty((self.height, self.width), np.float32)
        cl.enqueue_copy(queue, image, self._image, is_blocking=True)
        return RenderResult(image, nonfinite)

    def _ensure_list(self, entries: int) -> cl.Buffer:
        """The tile-list buffer with room for ``entries``, grown geometrically."""
        if self._list is None or entries > self._list_entries:
            self._list_entries = min(max(entries, 2 * self._list_entries), self.list_capacity)
            self._list = cl.Buffer(
                self.runtime.context, cl.mem_flags.READ_WRITE,
                self._list_entries * self._entry_bytes,
            )
        return self._list
