"""The exact rasteriser (``render.method: exact``): every pixel centre within a disc.

The model (``cloudy`` adds ``exposure`` per particle within ``epsilon`` of a pixel
centre, ``smooth`` adds ``exposure * (epsilon - d)``) is documented in
``kernels/render.cl``; :mod:`particles.reference.render` evaluates it directly for the
tests. It reads the projection step's screen records (:mod:`particles.render.pipeline`).

Work per frame, all on the device except two small transfers:

1. ``bin_particles`` counts, per tile (16 x 16 pixels; 32 x 32 for discs over 64
   pixels in radius), the particles whose disc reaches the tile, and the live
   particles with a non-finite position; the host reads these few thousand counts and
   scans them into list offsets, which go back;
2. ``bin_particles`` again fills the per-tile particle lists;
3. ``gather`` (one work-group per tile) sums each pixel's hits over its tile's list
   into a 64-bit fixed-point accumulator;
4. ``finish`` converts the accumulator to float32 once; only that image comes back.

The lists are bounded (64 MiB by default). When a frame's particles touch more tile
slots than that, they are rendered in chunks of consecutive particles, each chunk
adding into the same device accumulator; fixed-point addition being associative, a
chunked frame is bit for bit the unchunked one.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from particles.errors import DeviceError
from particles.plan import WRITTEN, Footprint, Launch, PlanPart, ProgramBuild, Transfer
from particles.runtime.defines import Define
from particles.runtime.launch import Launcher
from particles.runtime.programs import Runtime
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import tuned_defines
from particles.scene.model import Render
from particles.scene.modes import MODES

#: Default bound on the per-tile lists: 64 MiB (8M float32 (u, v) entries).
DEFAULT_LIST_BUDGET_BYTES = 64 * 2**20

#: The fixed-point unit of one full-weight contribution, per mode (FIXED_ONE in render.cl).
FIXED_ONE = {name: mode.fixed_one for name, mode in MODES.items()}

#: Tile edges tried from the largest; a tile is one gather work-group.
TILE_SIZES = (32, 16, 8, 4, 2, 1)
#: Pixels of a row per gather work item (the OpenCL vector widths).
PIXEL_VECS = (1, 2, 4, 8, 16)
#: Discs wider than this (pixels of radius) get 32-pixel tiles: there the binning (an
#: atomic append per particle per tile touched) costs more than the rows a bigger tile
#: makes gather skip (measured on PoCL).
LARGE_DISC_PX = 64.0

_INDEX = np.dtype(np.uint32)


def choose_layout(settings: Render, traits: DeviceTraits, tile: int | None = None,
                  vec: int | None = None) -> tuple[int, int]:
    """The tile edge and the pixels per gather work item on a device with ``traits``.

    CPU devices get 16 pixels per work item (explicit SIMD vectors), others 1; the
    environment variable ``PARTICLES_PIXEL_VEC`` overrides it, as ``PARTICLES_LANES``
    does the per-particle kernels' width (particles.runtime.tuning): the image is the same bits
    either way (tests/test_render.py). Tiles are 32 pixels for discs over LARGE_DISC_PX
    in radius, else 16; smaller where the device's work-groups are smaller than a
    tile."""
    if vec is None:
        override = os.environ.get("PARTICLES_PIXEL_VEC", "").strip()
        vec = int(override) if override.isdigit() else (16 if traits.is_cpu else 1)
        # Gather's widest vectors are PIXEL_VEC reals and longs (8 bytes): within what
        # the device's vector probe allows (particles.runtime.health).
        while vec > 1 and not traits.fits(vec, 8):
            vec //= 2
    if vec not in PIXEL_VECS:
        raise ValueError(f"pixel_vector must be one of {PIXEL_VECS}, got {vec!r}")
    if tile is not None:
        if tile not in TILE_SIZES:
            raise ValueError(f"tile_size must be one of {TILE_SIZES}, got {tile!r}")
        candidates: tuple[int, ...] = (tile,)
    elif settings.epsilon / settings.pixel_size > LARGE_DISC_PX:
        candidates = TILE_SIZES
    else:
        candidates = TILE_SIZES[1:]
    for t in candidates:
        v = min(vec, t)
        if (t // v) * t <= traits.max_work_group:
            return t, v
    raise DeviceError(f"{traits.label} cannot run a render tile of {candidates[-1]} pixels")


def per_particle_radius(settings: Render) -> bool:
    """Whether discs have sizes of their own (a perspective camera's shrink with depth,
    or the emitters' looks' sizes)."""
    return settings.particle_sizes or (settings.camera is not None
                                       and settings.camera.projection == "perspective")


def depth_of_field(settings: Render) -> bool:
    """Whether discs are widened by a thin lens (camera.fStop and focusDistance): their
    hits then carry a light weight (render.cl's DEPTH_OF_FIELD). Not with the looks'
    sizes: the tint pass widens those discs and weighs their light itself (tint.cl's
    LOOK_DEFOCUS), after giving them their sizes."""
    return (settings.camera is not None and settings.camera.projection == "perspective"
            and settings.camera.depth_of_field and not settings.particle_sizes)


def image_channels(tint_channels: int) -> int:
    """Planes of the image: 3 for colour, else 1 (grey, tinted or not)."""
    return 3 if tint_channels == 3 else 1


def program_defines(settings: Render, precision: Mapping[str, Define], tile: int, vec: int,
                    tint_channels: int = 0, depth_pass: bool = False) -> dict[str, Define]:
    """render.cl's defines (before the device's choices): the plan's
    (:meth:`ExactRasteriser.plan_part`), and those of the layouts and the depth pass
    the plan does not hold (:meth:`ExactRasteriser._checked_layout`). ``precision``: the
    scene's precision define (:func:`particles.render.pipeline.rasteriser_precision`)."""
    defines: dict[str, Define] = dict(precision)
    # The depth pass tests coverage only: any disc profile will do (the preview has none).
    defines["RENDER_CLOUDY" if depth_pass else MODES[settings.mode].define] = True
    defines["TILE_SIZE"] = tile
    defines["PIXEL_VEC"] = vec
    if tint_channels:
        defines["TINT_CHANNELS"] = tint_channels
    if per_particle_radius(settings):
        defines["ENTRY_RADIUS"] = True
    if depth_of_field(settings) and not depth_pass:
        # The depth image tests coverage only: the widened radius, no light weight.
        defines["DEPTH_OF_FIELD"] = True
    if depth_pass:
        defines["DEPTH_PASS"] = True
    elif composites_over(settings, tint_channels):
        defines["OVER"] = True
    return defines


def composites_over(settings: Render, tint_channels: int) -> bool:
    """Whether the image is composited front to back (some emitter's look has ``blend:
    over``): render.cl's OVER, which sorts every tile's list by depth."""
    return settings.over and tint_channels > 0


def entry_reals(settings: Render, tint_channels: int = 0, depth_pass: bool = False) -> int:
    """Reals per tile-list entry (render.cl's ENTRY_REALS)."""
    over = not depth_pass and composites_over(settings, tint_channels)
    return (2 + per_particle_radius(settings) + depth_pass
            + (depth_of_field(settings) and not depth_pass) + tint_channels + 3 * over)


def fixed_one(settings: Render, tint_channels: int) -> float:
    """The fixed-point unit of a full-weight hit (render.cl's FIXED_ONE): weighted hits
    (tinted, or with depth of field) count in 2^-30."""
    if tint_channels or depth_of_field(settings):
        return 2.0**30
    return MODES[settings.mode].fixed_one


def tile_grid(settings: Render, tile: int) -> tuple[int, int]:
    w, h = settings.resolution
    return -(-w // tile), -(-h // tile)


class ExactRasteriser:
    """The exact rasteriser over a screen buffer (see the module docstring).

    ``defines``: render.cl's program as the frame plan holds it (:meth:`plan_part`),
    which the rasteriser builds, in the layout it names; None (the depth pass, which no
    plan holds): :func:`choose_layout`'s. ``precision`` is the scene's precision define,
    for the programs the plan does not hold. ``list_budget_bytes`` bounds the tile lists
    (a chunked render is exact, only slower); ``tile_size`` forces a tile edge and
    ``pixel_vector`` the pixels per gather work item; neither changes the image.
    ``tint_channels`` (0, 1 or 3): the particles' weights per channel come from the
    tint pass (:mod:`particles.look`). ``depth_pass``: this rasteriser makes the
    depth image (:meth:`rasterise_depth`) instead."""

    method = "exact"
    source = "render.cl"

    def __init__(self, runtime: Runtime, launcher: Launcher, settings: Render, real: np.dtype,
                 precision: Mapping[str, Define], *,
                 defines: Mapping[str, Define] | None = None,
                 list_budget_bytes: int = DEFAULT_LIST_BUDGET_BYTES,
                 tile_size: int | None = None, pixel_vector: int | None = None,
                 tint_channels: int = 0, depth_pass: bool = False) -> None:
        self.runtime = runtime
        self.launcher = launcher
        self.settings = settings
        self.real = real
        self.width, self.height = settings.resolution
        self.pixels = self.width * self.height
        self.precision = dict(precision)
        self.tint_channels = 0 if depth_pass else tint_channels
        self.depth_pass = depth_pass
        self.channels = image_channels(self.tint_channels)
        #: render.cl's defines as built (the device's choices included).
        self.defines = self._checked_layout(defines, tile_size, pixel_vector)
        self.tile_size = int(self.defines["TILE_SIZE"])
        self.pixel_vector = int(self.defines["PIXEL_VEC"])
        self.tiles_x, self.tiles_y = tile_grid(settings, self.tile_size)
        self.tiles = self.tiles_x * self.tiles_y
        # A list entry is a particle's screen (u, v), and its radius, depth and weights
        # where the variant needs them.
        self._entry_bytes = entry_reals(settings, self.tint_channels,
                                        depth_pass) * self.real.itemsize
        # One particle touches at most every tile once, so a list of `tiles` entries
        # always fits a chunk of one particle: the chunk loop always makes progress.
        # Offsets are uint32, hence the last bound.
        max_entries = runtime.device.max_mem_alloc_size // self._entry_bytes
        budget_entries = list_budget_bytes // self._entry_bytes
        self.list_capacity = max(min(budget_entries, max_entries, 2**32 - 1), self.tiles)
        #: Front-to-back compositing: every particle in one chunk (the order is by depth
        #: over all of them), its lists sorted into a second buffer as long.
        self.over = not depth_pass and composites_over(settings, self.tint_channels)
        if self.over:
            self.list_capacity = max(min(max_entries, 2**32 - 1), self.tiles)
        self._sorted: cl.Buffer | None = None
        #: The last frame's premultiplied alpha of the "over" particles ((h, w) float32;
        #: None without "over" compositing).
        self.last_alpha: np.ndarray | None = None
        ctx, mf = runtime.context, cl.mem_flags
        if depth_pass:
            self._accum = cl.Buffer(ctx, mf.READ_WRITE, self.pixels * self.real.itemsize)
        else:
            self._accum = cl.Buffer(ctx, mf.READ_WRITE, self.pixels * 8 * self.channels)
            self._image = cl.Buffer(ctx, mf.WRITE_ONLY, self.pixels * 4 * self.channels)
            self._coverage = cl.Buffer(ctx, mf.READ_WRITE, self.pixels * 4)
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
        #: With depth of field, the pinhole disc radius times the depth (camera.h's sf,
        #: in the kernels' real) of the camera whose records are rasterised: the
        #: renderer sets it with each projection (a camera's fov may move).
        self.radius_depth: float | None = None
        if depth_of_field(settings) and not depth_pass:
            from particles.scene.camera import camera_at

            self.radius_depth = float(self.real.type(camera_at(settings, 0.0).kernel_values(
                settings.resolution, settings.epsilon)[15]))
        # With depth_pass, gather makes the depth image instead (render.cl, DEPTH_PASS).
        names = ("bin_particles", "gather") if depth_pass else (
            ("bin_particles", "sort_tiles", "gather") if self.over
            else ("bin_particles", "gather", "finish"))
        self._kernels = {name: runtime.kernel(self.source, self.defines, name)
                         for name in names}

    def _checked_layout(self, planned: Mapping[str, Define] | None, tile: int | None,
                        vec: int | None) -> Mapping[str, Define]:
        """The defines of the layout to build: the planned program's layout (else
        :func:`choose_layout`'s, or the one forced), then the built gather kernel's own
        limit (registers can make it lower than the device's), trying smaller tiles if
        needed. The planned program is built as it is; a layout it does not name (forced,
        smaller, or the depth pass's) gets :func:`program_defines`, as the plan's did."""
        if planned is not None and tile is None and vec is None:
            t, v = int(planned["TILE_SIZE"]), int(planned["PIXEL_VEC"])
        else:
            t, v = choose_layout(self.settings, self.runtime.traits, tile, vec)
        device = self.runtime.device
        for t2 in (t, *(x for x in TILE_SIZES if x < t)) if tile is None else (t,):
            v2 = min(v, t2)
            if planned is not None and (planned["TILE_SIZE"], planned["PIXEL_VEC"]) == (t2, v2):
                defines = planned
            else:
                defines = self.runtime.tuned(self.source, program_defines(
                    self.settings, self.precision, t2, v2, self.tint_channels, self.depth_pass))
            kernel = self.runtime.kernel(self.source, defines, "gather")
            limit = kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE,
                                               device)
            if (t2 // v2) * t2 <= limit:
                return defines
        raise DeviceError(f"{self.runtime.device_name} cannot run a render tile of {t} pixels")

    @classmethod
    def plan_part(cls, settings: Render, traits: DeviceTraits,
                  precision: Mapping[str, Define], tint_channels: int = 0) -> PlanPart:
        tile, vec = choose_layout(settings, traits)
        tiles_x, tiles_y = tile_grid(settings, tile)
        tiles = tiles_x * tiles_y
        w, h = settings.resolution
        channels = image_channels(tint_channels)
        source = cls.source
        defines = tuned_defines(traits, source, program_defines(settings, precision, tile, vec,
                                                                tint_channels))
        chunk = "per chunk of the particles (one unless the tile lists exceed 64 MiB)"
        launches = (
            Launch("bin_particles", source, WRITTEN, "slots in use (count, then fill, "
                   f"{tile}x{tile}-pixel tiles)", times=2,
                   condition=f"{chunk}; the fill only when a disc is in view"),
            Launch("gather", source, WRITTEN, f"{tiles} tiles of {tile}x{tile} pixels",
                   condition=f"{chunk}; only when a disc is in view"),
            Launch("finish", source, WRITTEN, f"{w * h:,} pixels"),
        )
        over = composites_over(settings, tint_channels)
        if over:
            launches = (
                launches[0],
                Launch("sort_tiles", source, WRITTEN, f"{tiles} tiles (each list by depth, "
                       "front to back)", condition="only when a disc is in view"),
                dataclasses.replace(launches[1], work_items=launches[1].work_items
                                    + ", composited front to back into the image"),
            )
        transfers = (
            Transfer(f"tile counts ({tiles + 1} x 4 B)", "device->host", (tiles + 1) * 4,
                     WRITTEN, chunk),
            Transfer(f"tile list offsets ({tiles} x 4 B)", "host->device", tiles * 4, WRITTEN,
                     f"{chunk}; only when a disc is in view"),
            Transfer(f"rendered image ({w}x{h}x{channels} float32)", "device->host",
                     w * h * 4 * channels, WRITTEN),
        )
        if over:
            transfers += (Transfer(
                f"the image's alpha ({w}x{h} float32: the \"over\" particles' coverage)",
                "device->host", w * h * 4, WRITTEN),)
        return PlanPart((ProgramBuild(source, defines, "on the first written frame"),),
                        launches, transfers)

    @classmethod
    def footprint(cls, settings: Render, traits: DeviceTraits, real_bytes: int,
                  tint_channels: int = 0, depth_pass: bool = False,
                  capacity: int | None = None) -> Footprint:
        """What the rasteriser holds: its accumulator and image (or the depth image),
        the tile tables, and tile lists up to their budget (and at least one entry a
        tile: a chunk of one particle); on the host, the image it downloads (the depth
        pass: in the precision, then as float32).

        The lists grow only as far as a frame needs (:meth:`_ensure_list`) and one slot
        is in each tile at most once, so with ``capacity`` slots they never pass
        ``capacity`` entries a tile: a small scene on a small device is not refused for
        a budget it cannot fill."""
        tile, _ = choose_layout(settings, traits)
        tiles_x, tiles_y = tile_grid(settings, tile)
        tiles = tiles_x * tiles_y
        w, h = settings.resolution
        pixels = w * h
        tint = 0 if depth_pass else tint_channels
        channels = image_channels(tint)
        entry = entry_reals(settings, tint, depth_pass) * real_bytes
        budget = min(DEFAULT_LIST_BUDGET_BYTES, traits.max_alloc_bytes)
        if capacity is not None:
            budget = min(budget, max(capacity, 1) * tiles * entry)
        lists = max(budget, tiles * entry)
        if not depth_pass and composites_over(settings, tint):
            lists *= 2  # the sorted copy
        tables = 3 * (tiles + 1) * _INDEX.itemsize
        if depth_pass:
            return Footprint.buffers(pixels * real_bytes, tables, lists,
                                     host=pixels * (real_bytes + 4))
        return Footprint.buffers(pixels * 8 * channels, pixels * 4 * channels, tables, lists,
                                 host=pixels * 4 * channels)

    def blank(self) -> np.ndarray:
        shape = (self.height, self.width) if self.channels == 1 else (
            self.height, self.width, self.channels)
        return np.zeros(shape, np.float32)

    def rasterise(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None = None
                  ) -> tuple[np.ndarray, int]:
        """The image of ``count`` screen records (weighted by ``tint``, the tint pass's
        records, when the rasteriser has tint channels), and the non-finite count."""
        if self.tint_channels and tint is None:
            raise ValueError("this rasteriser weighs particles by the tint pass: pass tint")
        st = self.settings
        if self.over:
            # Composited straight into the image (gather's OVER), in light units.
            self._over_scale = st.exposure * MODES[st.mode].peak(st.epsilon)
            self.launcher.fill(self._image, np.float32(0), self.pixels * 4 * self.channels)
            self.launcher.fill(self._coverage, np.float32(0), self.pixels * 4)
        self._bin_and_gather(screen, count, tint)
        if not self.over:
            scale = (st.exposure * MODES[st.mode].peak(st.epsilon)
                     / fixed_one(st, self.tint_channels))
            self.launcher.launch("finish", self._kernels["finish"], self.pixels, self._accum,
                                 self.real.type(scale), np.uint32(self.pixels), self._image)
        image = self.blank()
        self.launcher.download(image, self._image)
        if self.over:
            self.last_alpha = np.empty((self.height, self.width), np.float32)
            self.launcher.download(self.last_alpha, self._coverage)
        return image, self._nonfinite_last

    def rasterise_depth(self, screen: cl.Buffer, count: int) -> np.ndarray:
        """(h, w) float32: the least camera depth of the discs over each pixel centre
        (+inf where none); a ``depth_pass`` rasteriser's."""
        if not self.depth_pass:
            raise ValueError("built without depth_pass")
        self._bin_and_gather(screen, count, None)
        depth = np.empty((self.height, self.width), self.real)
        self.launcher.download(depth, self._accum)
        return depth.astype(np.float32)

    def _bin_and_gather(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None) -> None:
        """Steps 1 - 3 of the module docstring into the accumulator (the depth image for
        a depth pass), chunked to the list budget."""
        self.chunks_last_frame = 0
        launcher = self.launcher
        st = self.settings
        real = self.real.type
        radius_px = st.epsilon / st.pixel_size
        t, v = self.tile_size, self.pixel_vector
        if self.depth_pass:
            launcher.fill(self._accum, real(np.inf), self.pixels * self.real.itemsize)
        else:
            launcher.fill(self._accum, np.int64(0), self.pixels * 8 * self.channels)
        gather = self._kernels["gather"]
        bin_kernel = self._kernels["bin_particles"]
        nonfinite = 0
        counts = np.empty(self.tiles + 1, _INDEX)
        offsets = np.empty(self.tiles, _INDEX)
        lens = () if self.radius_depth is None else (real(self.radius_depth),)
        start = 0
        chunk = min(self._chunk_hint or count, count)
        while start < count:
            n = min(chunk, count - start)
            bin_args = (screen, np.uint32(start), np.uint32(n), np.int32(self.width),
                        np.int32(self.height), np.int32(self.tiles_x), np.int32(self.tiles))
            launcher.fill(self._counts, np.uint32(0), (self.tiles + 1) * _INDEX.itemsize)
            launcher.launch("bin_particles", bin_kernel, n, *bin_args, np.int32(0),
                            self._counts, None, None, None, None, *lens)
            launcher.download(counts, self._counts)
            total = int(counts[: self.tiles].sum(dtype=np.int64))
            if self.over and total > self.list_capacity:
                raise DeviceError(
                    f'"over" compositing needs every particle\'s tile entries at once: '
                    f"{total:,} entries of {self._entry_bytes} B are more than "
                    f"{self.runtime.device_name} allocates in one buffer; use fewer or "
                    "smaller particles, or a lower resolution")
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
                launcher.upload(self._offsets, offsets, blocking=True)
                tile_list = self._ensure_list(total)
                launcher.fill(self._cursor, np.uint32(0), self.tiles * _INDEX.itemsize)
                launcher.launch("bin_particles", bin_kernel, n, *bin_args, np.int32(1),
                                self._counts, self._cursor, self._offsets, tile_list, tint,
                                *lens)
                if self.over:
                    tile_list = self._sort(tile_list, total)
                    launcher.launch_shaped(
                        "gather", gather, (self.tiles_x * (t // v), self.tiles_y * t),
                        (t // v, t), self._counts, self._cursor, self._offsets, tile_list,
                        real(radius_px), real(1.0 / radius_px), np.int32(self.width),
                        np.int32(self.height), np.int32(self.tiles_x),
                        real(self._over_scale), self._image, self._coverage)
                    start += n
                    continue
                launcher.launch_shaped(
                    "gather_depth" if self.depth_pass else "gather", gather,
                    (self.tiles_x * (t // v), self.tiles_y * t), (t // v, t),
                    self._counts, self._cursor, self._offsets, tile_list,
                    real(radius_px), real(1.0 / radius_px),
                    np.int32(self.width), np.int32(self.height), np.int32(self.tiles_x),
                    self._accum)
            start += n
            # Grow the chunk again when this one used under half the budget.
            if total * 2 < self.list_capacity and n == chunk:
                chunk = min(2 * chunk, count)
        self._chunk_hint = chunk if chunk < count else None
        self._nonfinite_last = nonfinite

    def _sort(self, tile_list: cl.Buffer, entries: int) -> cl.Buffer:
        """Every tile's list in front-to-back order (render.cl's sort_tiles), in a
        second buffer as long as the first."""
        if self._sorted is None or self._sorted.size < self._list.size:
            self._sorted = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                     self._list.size)
        group = min(64, self.runtime.traits.max_work_group)
        self.launcher.launch_shaped("sort_tiles", self._kernels["sort_tiles"],
                                    (self.tiles * group,), (group,), self._counts,
                                    self._cursor, self._offsets, tile_list, self._sorted)
        return self._sorted

    def _ensure_list(self, entries: int) -> cl.Buffer:
        """The tile-list buffer with room for ``entries``, grown geometrically."""
        if self._list is None or entries > self._list_entries:
            self._list_entries = min(max(entries, 2 * self._list_entries), self.list_capacity)
            self._list = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                   self._list_entries * self._entry_bytes)
        return self._list
