"""The classified transfer function: what the GPU holds of one TF at one unit, step and table
size. The 1D TF table, the integral functions (preint-approx), the full pre-integration table
(preint, built on the GPU), adaptive pre-integration's tables (the step's and half the step's
as one texture array) and running count of the TF's sharp cells (core.preintegration.sharp_cells), and the per-brick occupancy
(empty-space skipping), each made on first use and cached by ``tf.key``. A multi-channel frame reads each channel's tables as one
layer of a texture array (:meth:`TransferTables.channel_tables`), and an occupancy where a brick
is empty where every shown channel is (:meth:`TransferTables.channel_occupancy`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..channels import emitted_segments
from ..errors import GpuError, SettingsError
from ..limits import describe_bytes
from ..occupancy import FREE, skip_levels, step_multipliers
from ..preintegration import (
    SHARP_MARGIN_CELLS,
    SHARP_MARGIN_FRACTION,
    integral_functions,
    sharp_cells,
    sharp_prefix,
)
from ..settings import SETTINGS, RenderSettings
from ..shaders import preintegrate_defines
from ..transfer import TransferFunction
from .gl import GLCache, bind_texture, check_gl, clamp_linear, nearest, release, set_uniforms
from .memory import GpuMemory
from .programs import ProgramLibrary
from .volume_texture import GpuVolume

CACHE_SIZE = 8  # entries of each kind kept per context
TABLE_BITS = (32, 8)  # float tables, or 8 bits per channel as on the paper's era's hardware
RGBA32F_BYTES = 16
RGBA8_BYTES = 4
ADAPTIVE_PREINT = "ADAPTIVE_PREINT"  # the ray caster's switch for adaptive pre-integration (adaptive.glsl)
SPLIT_ERROR = "SPLIT_ERROR"  # with it: the per-pixel error indicator as a second output
# adaptive.glsl: a split segment takes this many loop iterations more than a whole one, each
# with one volume fetch and one piece classified (the bench counts splits by them)
SPLIT_ITERATIONS = 2


def adaptive_preint(settings: RenderSettings) -> bool:
    """Whether a one-channel frame of ``settings`` splits sharp segments: the setting is on and
    applies (preint, a compositing that integrates segments)."""
    return settings.adaptive_preint and SETTINGS["adaptive_preint"].is_active(lambda name: getattr(settings, name))


@dataclass(frozen=True)
class Classification:
    """The CPU-side description of one classified TF: what its tables depend on."""

    tf: TransferFunction
    unit: float
    step: float
    settings: RenderSettings

    @property
    def tf_key(self) -> tuple:
        return (self.tf.key, self.unit, self.settings.table_size)

    @property
    def preint_key(self) -> tuple:
        return (*self.tf_key, self.settings.preint_table_size, float(self.step),
                preintegrate_defines(self.settings))

    @property
    def half(self) -> Classification:
        """The classification of half the step: adaptive pre-integration's half segments."""
        return replace(self, step=0.5 * self.step)

    def table_bytes(self, table_bits: int) -> int:
        """GPU bytes of the tables this classification reads (occupancy aside: two bytes a brick;
        with adaptive_preint, wherever the setting is on, the step's and half the step's tables
        again as adaptive.glsl's texture array)."""
        nbytes = self.settings.table_size * RGBA32F_BYTES
        if self.settings.classification_mode.preint_table:
            n = self.settings.preint_table_size
            tables = 3 if self.settings.adaptive_preint else 1
            nbytes += tables * n * n * (RGBA32F_BYTES + (RGBA8_BYTES if table_bits == 8 else 0))
        elif self.settings.classification_mode.integral_functions:
            nbytes += self.settings.table_size * RGBA32F_BYTES
        return nbytes


class TransferTables:
    """The GL textures of classified TFs, least recently used first out.

    table_bits: 32 keeps the pre-integration table in float; 8 reads the GPU-built float table
    back, rounds it to 1/255 and re-uploads it as RGBA8 (for the bench's quantisation study).
    """

    def __init__(self, ctx, programs: ProgramLibrary, stats, memory: GpuMemory, table_bits: int = 32) -> None:
        if table_bits not in TABLE_BITS:
            raise SettingsError(f"table_bits must be one of {TABLE_BITS}, got {table_bits!r}")
        self.ctx = ctx
        self.memory = memory
        self.programs = programs
        self.stats = stats
        self.table_bits = table_bits
        self.last_table_ms: float | None = None  # GPU time of the last pre-integration build
        self._tf = GLCache(CACHE_SIZE)
        self._integrals = GLCache(CACHE_SIZE)
        self._preint = GLCache(CACHE_SIZE)
        self._occupancy = GLCache(CACHE_SIZE)
        self._channels = GLCache(CACHE_SIZE)
        self._sharp = GLCache(CACHE_SIZE)
        self._split = GLCache(CACHE_SIZE)

    def tf_table(self, c: Classification) -> tuple[object, np.ndarray]:
        """The 1D table as a texture and as the (n, 4) float32 array it was made from."""
        size = c.settings.table_size

        def make():
            table = c.tf.table(size, c.unit)
            tex = self.ctx.texture((size, 1), 4, table.tobytes(), dtype="f4")
            clamp_linear(tex)
            check_gl(self.ctx, f"uploading the {size}-entry transfer-function table")
            self.stats["tf_uploads"] += 1
            return tex, table

        return self._tf.get_or_make(c.tf_key, make)

    def integrals(self, c: Classification):
        """The integral functions K, T of preint-approx as a 1D texture."""
        size = c.settings.table_size

        def make():
            integrals = integral_functions(self.tf_table(c)[1]).astype(np.float32)
            tex = self.ctx.texture((size, 1), 4, integrals.tobytes(), dtype="f4")
            clamp_linear(tex)
            check_gl(self.ctx, f"uploading the {size}-entry integral table")
            self.stats["integral_builds"] += 1
            return tex

        return self._integrals.get_or_make(c.tf_key, make)

    def preint(self, c: Classification):
        """The full pre-integration table for c's step, built on the GPU."""
        return self._preint.get_or_make(c.preint_key, lambda: self._build_preint(c))[0]

    def _build_preint(self, c: Classification, counter: str = "preint_builds") -> tuple:
        n = c.settings.preint_table_size
        if not self.memory.fits(c.table_bytes(self.table_bits)):
            raise GpuError(f"the {n} x {n} pre-integration table ({describe_bytes(c.table_bytes(self.table_bits))}) "
                           f"does not fit {self.memory.describe()}")
        program = self.programs.get("preintegrate", preintegrate_defines(c.settings))
        tex = self.ctx.texture((n, n), 4, dtype="f4")
        clamp_linear(tex)
        # kept with its texture: releasing a bound framebuffer leaves moderngl a stale binding
        fbo = self.ctx.framebuffer(color_attachments=[tex])
        check_gl(self.ctx, f"allocating the {n} x {n} pre-integration table")
        set_uniforms(program, {"u_tf_size": float(c.settings.table_size),
                               "u_table_size": float(n), "u_step": float(c.step)})
        bind_texture(self.tf_table(c)[0], "u_tf")
        fbo.use()
        self.last_table_ms = self.programs.draw(program, f"building the {n} x {n} pre-integration table")
        self.stats[counter] += 1
        if self.table_bits == 8:
            exact = np.frombuffer(tex.read(), dtype=np.float32)
            quantized = np.rint(np.clip(exact, 0.0, 1.0) * 255.0).astype(np.uint8)
            tex8 = self.ctx.texture((n, n), 4, quantized.tobytes(), dtype="f1")
            clamp_linear(tex8)
            check_gl(self.ctx, f"uploading the {n} x {n} 8-bit pre-integration table")
            self.stats["table8_builds"] += 1
            return tex8, tex, fbo
        return tex, fbo

    def sharp(self, c: Classification):
        """The running count of c's sharp cells (core.preintegration.sharp_prefix) as a
        nearest-filtered (table_size x 1) float texture: adaptive.glsl's range test."""
        def make():
            prefix = sharp_prefix(sharp_cells(self.tf_table(c)[1], c.step)).astype(np.float32)
            tex = self.ctx.texture((prefix.size, 1), 1, prefix.tobytes(), dtype="f4")
            nearest(tex)
            check_gl(self.ctx, f"uploading the {prefix.size}-entry sharp-cell count")
            self.stats["sharp_builds"] += 1
            return tex

        return self._sharp.get_or_make((*c.tf_key, float(c.step)), make)

    def split_tables(self, c: Classification):
        """c's pre-integration tables for its step and for half of it as the two layers of a
        texture array (adaptive.glsl reads either with one instruction); the half-step table is
        built for it (counted apart from the full tables) and released once copied."""
        n = c.settings.preint_table_size

        def values(tex) -> bytes:
            table = np.frombuffer(tex.read(), dtype=np.uint8 if self.table_bits == 8 else np.float32)
            return (table / 255.0 if self.table_bits == 8 else table).astype(np.float32).tobytes()

        def make():
            half = self._build_preint(c.half, "half_preint_builds")
            try:
                tex = self._array((n, n), [values(self.preint(c)), values(half[0])], "f4")
            finally:
                release(half)
            check_gl(self.ctx, f"uploading the {n} x {n} step and half-step tables")
            return tex

        return self._split.get_or_make(c.preint_key, make)

    def bind_adaptive(self, program, c: Classification) -> None:
        """Binds adaptive pre-integration's tables for c (the step and half-step tables and the
        sharp cells) and sets the margin of its range test."""
        bind_texture(self.split_tables(c), "u_split_tables")
        bind_texture(self.sharp(c), "u_sharp")
        set_uniforms(program, {"u_sharp_margin": (SHARP_MARGIN_FRACTION,
                                                  SHARP_MARGIN_CELLS / (c.settings.table_size - 1))})

    def occupancy(self, c: Classification, volume_id: int, uploaded: GpuVolume, window: tuple[float, float]):
        """Per brick of ``uploaded``, for c's TF in ``window``: r = core.occupancy.skip_levels,
        g = step_multipliers (the byte is the multiplier: raycast.glsl reads g * 255)."""
        key = (volume_id, uploaded.version, uploaded.dims, uploaded.brick, window, *c.tf_key)  # its grain too

        def make():
            lo, hi = uploaded.brick_ranges
            table = self.tf_table(c)[1]
            grid = np.stack([skip_levels(lo, hi, window, table[:, 3]),
                             step_multipliers(lo, hi, window, table, c.settings.preint_table_size)], axis=-1)
            return self._occupancy_texture(grid)

        return self._occupancy.get_or_make(key, make)

    def channel_tables(self, classifications: tuple[Classification, ...]) -> tuple[object, object | None]:
        """(the channels' TF tables, the tables their classification reads: None for post) as
        texture arrays, layer c channel c's; every classification shares its settings (each its own step)."""
        settings = classifications[0].settings
        key = (settings.classification, *(c.preint_key for c in classifications))

        def make():
            size = settings.table_size
            tfs = self._array((size, 1), [self.tf_table(c)[1].tobytes() for c in classifications], "f4")
            tables = None
            if settings.classification_mode.preint_table:
                # each channel's table as emitted light and optical depth (core.channels), in
                # float whatever table_bits says: the channels add them
                n = settings.preint_table_size
                tables = self._array((n, n), [emitted_segments(np.frombuffer(self.preint(c).read(), np.float32)
                                                               .reshape(n, n, 4).astype(np.float64))
                                              .astype(np.float32).tobytes() for c in classifications], "f4")
            elif settings.classification_mode.integral_functions:
                tables = self._array((size, 1), [integral_functions(self.tf_table(c)[1]).astype(np.float32).tobytes()
                                                 for c in classifications], "f4")
            check_gl(self.ctx, f"uploading the tables of {len(classifications)} channels")
            self.stats["channel_table_builds"] += 1
            return tfs if tables is None else (tfs, tables)

        made = self._channels.get_or_make(key, make)
        return made if isinstance(made, tuple) else (made, None)

    def _array(self, size: tuple[int, int], layers: list[bytes], dtype: str):
        """A texture array of ``layers`` (RGBA, ``size`` each), linear and clamped."""
        tex = self.ctx.texture_array((*size, len(layers)), 4, b"".join(layers), dtype=dtype)
        clamp_linear(tex)
        return tex

    def channel_occupancy(self, classifications: tuple[Classification, ...], shown: tuple[bool, ...], volume_id: int,
                          uploaded: GpuVolume, windows: tuple[tuple[float, float], ...]):
        """The occupancy of a multi-channel volume: per brick the largest skip level of its
        shown channels (visible where one is, free where all are), step multiplier 1."""
        key = (volume_id, uploaded.version, uploaded.dims, windows, shown, *(c.tf_key for c in classifications))

        def make():
            lo, hi = uploaded.brick_ranges
            if lo.ndim == 3:  # one channel: its ranges have no channel axis
                lo, hi = lo[..., None], hi[..., None]
            levels = np.full(lo.shape[:3], FREE, dtype=np.uint8)
            for index, c in enumerate(classifications):
                if shown[index]:
                    table = self.tf_table(c)[1]
                    levels = np.maximum(levels, skip_levels(lo[..., index], hi[..., index], windows[index],
                                                            table[:, 3]))
            grid = np.stack([levels, np.ones_like(levels)], axis=-1)
            return self._occupancy_texture(grid)

        return self._occupancy.get_or_make(key, make)

    def _occupancy_texture(self, grid: np.ndarray):
        """The (z, y, x, 2) uint8 occupancy grid as a nearest-filtered 3D texture."""
        import moderngl

        nz, ny, nx, channels = grid.shape
        tex = self.ctx.texture3d((nx, ny, nz), channels, np.ascontiguousarray(grid), dtype="f1", alignment=1)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        check_gl(self.ctx, f"uploading the {nx} x {ny} x {nz} brick occupancy")
        self.stats["occupancy_builds"] += 1
        return tex

    def build(self, c: Classification) -> float:
        """Makes what c's classification needs (the 1D table, and the integral functions or the
        pre-integration table) and waits for the GPU; returns the wall time in ms."""
        start = time.perf_counter()
        self.tf_table(c)
        if c.settings.classification_mode.preint_table:
            self.preint(c)
        elif c.settings.classification_mode.integral_functions:
            self.integrals(c)
        self.ctx.finish()
        return (time.perf_counter() - start) * 1e3

    def bind(self, c: Classification) -> None:
        """Binds c's 1D table and the table its classification reads."""
        bind_texture(self.tf_table(c)[0], "u_tf")
        if c.settings.classification_mode.preint_table:
            bind_texture(self.preint(c), "u_table")
        elif c.settings.classification_mode.integral_functions:
            bind_texture(self.integrals(c), "u_table")

    def release(self) -> None:
        for cache in (self._tf, self._integrals, self._preint, self._occupancy, self._channels, self._sharp,
                      self._split):
            cache.clear()
