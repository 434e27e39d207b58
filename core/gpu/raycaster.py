"""The moderngl ray caster: owns GL resources, caches what only changes with its inputs.

The volume texture is uploaded once per Volume.version; the TF and pre-integration tables are
rebuilt only when the transfer function, the step length or the table settings change.
"""

from __future__ import annotations

import time
import weakref
from collections import Counter, OrderedDict

import numpy as np

from ..camera import Camera
from ..errors import SettingsError, VolRayError, VolumeFormatError
from ..occupancy import BRICK, brick_ranges, occupancy
from ..preintegration import integral_functions
from ..settings import MAX_RAYS, MAX_SAMPLES, RenderSettings
from ..shaders import preintegrate_defines, raycast_defines, shader_source
from ..transfer import TransferFunction
from ..volume import Volume
from .context import create_context

MAX_IMAGE_SIZE = 16384
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software")
_TEXTURE_DTYPES = {np.dtype(np.uint8): ("f1", 255.0), np.dtype(np.uint16): ("nu2", 65535.0),
                   np.dtype(np.float32): ("f4", 1.0)}


def subpixel_offsets(rays: int, jitter: bool) -> np.ndarray:
    """Fixed pixel offsets of the rays of one pixel: ray 0 at the centre, the others on the
    Halton (2, 3) sequence, so jittered images are deterministic."""
    out = np.zeros((MAX_RAYS, 2), dtype=np.float32)
    if jitter:
        for k in range(1, rays):
            out[k] = (_radical_inverse(k, 2) - 0.5, _radical_inverse(k, 3) - 0.5)
    return out


def _radical_inverse(i: int, base: int) -> float:
    result, f = 0.0, 1.0 / base
    while i:
        result += f * (i % base)
        i //= base
        f /= base
    return result


class _LRU(OrderedDict):
    """A small cache of GL objects that releases what it evicts."""

    def __init__(self, capacity: int) -> None:
        super().__init__()
        self.capacity = capacity

    def get_or_make(self, key, make):
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = make()
        while len(self) > self.capacity:
            _release(self.popitem(last=False)[1])
        return value

    def clear(self) -> None:
        for v in self.values():
            _release(v)
        super().clear()


def _release(obj) -> None:
    for o in obj if isinstance(obj, tuple) else (obj,):
        for attachment in getattr(o, "color_attachments", ()):
            attachment.release()
        if hasattr(o, "release"):
            o.release()


class Raycaster:
    """Renders volumes with a transfer function from a camera. One per GL context."""

    def __init__(self, ctx=None) -> None:
        import moderngl

        self._mgl = moderngl
        self.ctx = ctx if ctx is not None else create_context()
        self._owns_ctx = ctx is None
        self.stats: Counter = Counter()  # uploads, table builds, compiles: for tests and benches
        self.last_frame_ms: float | None = None
        self.last_table_ms: float | None = None  # the last pre-integration table build
        self._programs: dict = {}
        self._volumes: dict[int, tuple] = {}  # id -> (weakref, version, texture)
        self._brick_ranges: dict[int, tuple] = {}  # id -> (version, lo, hi)
        self._occupancy = _LRU(8)
        self._tf_tables = _LRU(8)
        self._preint_tables = _LRU(8)
        self._targets = _LRU(2)
        self._depth: tuple | None = None
        self._vao_cache: dict = {}
        self._timer = self.ctx.query(time=True)
        self.renderer_name = self.ctx.info.get("GL_RENDERER", "unknown")
        # llvmpipe's timer queries close before its rasterizer threads run: time it by the clock
        self.software = any(k in self.renderer_name.lower() for k in SOFTWARE_RENDERERS)
        self.timing_method = ("wall clock around glFinish (software renderer)" if self.software
                              else "GL timer query")

    # -- public -----------------------------------------------------------------------------
    def render(self, volume: Volume, tf: TransferFunction, camera: Camera,
               size: tuple[int, int] = (512, 512), settings: RenderSettings | None = None,
               depth: np.ndarray | None = None, window: tuple[float, float] | None = None) -> np.ndarray:
        """Premultiplied RGBA over transparent black, float32 (H, W, 4), row 0 at the top.

        depth: optional (H, W) window-space depth in [0, 1] of opaque geometry (row 0 at the
        top, as OpenGL's depth buffer read top-down); rays stop there. window: a value window
        (lo, hi) other than the volume's own, for objects that share one volume's texture.
        """
        fbo = self.target(size)
        width, height = fbo.size
        self.render_to(fbo, volume, tf, camera, settings, depth, window)
        pixels = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32)
        return pixels.reshape(height, width, 4)[::-1].copy()

    def render_to(self, fbo, volume: Volume, tf: TransferFunction, camera: Camera,
                  settings: RenderSettings | None = None, depth: np.ndarray | None = None,
                  window: tuple[float, float] | None = None) -> float:
        """Ray-casts into every pixel of ``fbo`` (nothing is cleared or blended); returns the
        GPU time of the frame in milliseconds (see ``timing_method``)."""
        settings = (settings or RenderSettings()).resolved(volume, tf)  # auto samples, table size
        lo, hi = _check_window(window or volume.window)
        # the texture holds stored values: data value + offset
        vlo, vhi = window = (lo + volume.value_offset, hi + volume.value_offset)
        width, height = fbo.size
        program = self._program("raycast", raycast_defines(settings))
        unit = tf.resolve_unit(volume.default_unit)
        diagonal = volume.diagonal
        step = max(settings.step(diagonal), diagonal / MAX_SAMPLES)
        texture, scale = self._volume_texture(volume)
        tf_texture, tf_table = self._tf_texture(tf, unit, settings.table_size)

        texture.use(0)
        tf_texture.use(1)
        if settings.classification == "preint":
            self._preint_texture(tf, tf_texture, unit, step, settings).use(2)
        elif settings.classification == "preint-approx":
            self._integral_texture(tf, tf_table, unit, settings.table_size).use(2)
        if depth is not None:
            self._depth_texture(depth, width, height).use(3)
        skip = settings.empty_skipping and settings.compositing != "mip"
        if skip:
            self._occupancy_texture(volume, window, tf, tf_table, unit, settings.table_size).use(4)

        uniforms = {
            "u_volume": 0, "u_tf": 1, "u_table": 2, "u_depth": 3, "u_use_depth": depth is not None,
            "u_extent": tuple(volume.extent), "u_window": (vlo / scale, scale / (vhi - vlo)),
            "u_viewport": (float(width), float(height)), "u_step": step,
            "u_rays": settings.rays, "u_max_segments": int(np.ceil(diagonal / step)) + 2,
            "u_termination": float(settings.termination), "u_tf_size": float(settings.table_size),
            "u_table_size": float(settings.preint_table_size), "u_unit": unit,
            "u_jitter": settings.jitter, "u_coherence": settings.coherence,
            "u_occupancy": 4, "u_skip_empty": skip,
            "u_brick_scale": tuple(np.array(volume.dims) / BRICK / volume.extent),
            "u_brick_count": tuple(float(-(-n // BRICK)) for n in volume.dims),
        }
        _set_uniforms(program, uniforms)
        for name, value in camera.ray_coefficients(width, height).items():
            _write_uniform(program, "u_" + name, value)
        _write_uniform(program, "u_subpixel", subpixel_offsets(settings.rays, settings.jitter))
        fbo.use()
        self.ctx.disable(self._mgl.BLEND | self._mgl.DEPTH_TEST)
        self.last_frame_ms = self._timed_draw(program)
        self.stats["frames"] += 1
        return self.last_frame_ms

    def target(self, size: tuple[int, int]):
        """The ray caster's own RGBA32F framebuffer of ``size`` (W, H), cached."""
        width, height = _check_size(size)
        return self._targets.get_or_make((width, height), lambda: self._make_target(width, height))

    def preint_table(self, tf: TransferFunction, unit: float, step: float,
                     settings: RenderSettings) -> np.ndarray:
        """The GPU-built pre-integration table as (n, n, 4) float32, [s_b, s_f] (for tests)."""
        tf_texture, _ = self._tf_texture(tf, unit, settings.table_size)
        tex = self._preint_texture(tf, tf_texture, unit, step, settings)
        n = settings.preint_table_size
        return np.frombuffer(tex.read(), dtype=np.float32).reshape(n, n, 4)

    def release(self) -> None:
        for _, _, tex in self._volumes.values():
            tex.release()
        self._volumes.clear()
        self._brick_ranges.clear()
        for cache in (self._tf_tables, self._preint_tables, self._targets, self._occupancy):
            cache.clear()
        if self._depth is not None:
            self._depth[1].release()
            self._depth = None
        for vao in self._vao_cache.values():
            vao.release()
        for prog in self._programs.values():
            prog.release()
        self._vao_cache.clear()
        self._programs.clear()
        self._timer = None
        if self._owns_ctx:
            self.ctx.release()

    def __enter__(self) -> Raycaster:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    # -- resources --------------------------------------------------------------------------
    def _program(self, name: str, defines: tuple[str, ...]):
        key = (name, defines)
        if key not in self._programs:
            try:
                self._programs[key] = self.ctx.program(
                    vertex_shader=shader_source(name, "vertex", defines),
                    fragment_shader=shader_source(name, "fragment", defines))
            except self._mgl.Error as e:
                raise VolRayError(f"shader {name} {defines} failed to compile: {e}") from None
            self.stats["compiles"] += 1
        return self._programs[key]

    def _timed_draw(self, program) -> float:
        """Draws the full-screen triangle; returns its GPU time in ms."""
        vao = self._vao(program)
        if self.software:
            start = time.perf_counter()
            vao.render(self._mgl.TRIANGLES, vertices=3)
            self.ctx.finish()
            return (time.perf_counter() - start) * 1e3
        with self._timer:
            vao.render(self._mgl.TRIANGLES, vertices=3)
        return self._timer.elapsed / 1e6

    def _vao(self, program):
        key = id(program)
        if key not in self._vao_cache:
            self._vao_cache[key] = self.ctx.vertex_array(program, [])
        return self._vao_cache[key]

    def _make_target(self, width: int, height: int):
        tex = self.ctx.texture((width, height), 4, dtype="f4")
        return self.ctx.framebuffer(color_attachments=[tex])

    def _volume_texture(self, volume: Volume):
        for key, (ref, _, tex) in list(self._volumes.items()):  # drop textures of dead volumes
            if ref() is None:
                tex.release()
                del self._volumes[key]
        dtype = volume.data.dtype.newbyteorder("=")
        gl_dtype, scale = _TEXTURE_DTYPES[dtype]
        entry = self._volumes.get(id(volume))
        if entry is not None and entry[0]() is volume and entry[1] == volume.version:
            return entry[2], scale
        if entry is not None:
            entry[2].release()
        limit = self.ctx.info.get("GL_MAX_3D_TEXTURE_SIZE", 2048)
        if max(volume.dims) > limit:
            raise VolumeFormatError(volume.name, f"dims {volume.dims} exceed this GPU's 3D texture limit {limit}")
        data = np.ascontiguousarray(volume.data, dtype=dtype)
        if dtype.kind == "f" and not np.isfinite(data).all():
            lo, hi = volume.stored_window
            data = np.nan_to_num(data, nan=lo, posinf=hi, neginf=lo)
        try:
            tex = self.ctx.texture3d(volume.dims, 1, data, dtype=gl_dtype, alignment=1)
        except self._mgl.Error as e:
            raise VolumeFormatError(volume.name, f"cannot upload {volume.dims} {dtype} to the GPU: {e}") from None
        tex.filter = (self._mgl.LINEAR, self._mgl.LINEAR)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False  # clamp to edge, as the reference
        self._volumes[id(volume)] = (weakref.ref(volume), volume.version, tex)
        self.stats["volume_uploads"] += 1
        return tex, scale

    def _occupancy_texture(self, volume: Volume, window: tuple[float, float], tf: TransferFunction,
                           table: np.ndarray, unit: float, size: int):
        cached = self._brick_ranges.get(id(volume))
        if cached is None or cached[0] != volume.version or cached[1]() is not volume:
            for key, (_, ref, *_) in list(self._brick_ranges.items()):
                if ref() is None:
                    del self._brick_ranges[key]
            cached = (volume.version, weakref.ref(volume), *brick_ranges(volume.data, BRICK))
            self._brick_ranges[id(volume)] = cached
        _, _, lo, hi = cached
        key = (id(volume), volume.version, window, _tf_key(tf), unit, size)

        def make():
            grid = occupancy(lo, hi, window, table[:, 3])
            nz, ny, nx = grid.shape
            tex = self.ctx.texture3d((nx, ny, nz), 1, np.ascontiguousarray(grid), dtype="f1", alignment=1)
            tex.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            self.stats["occupancy_builds"] += 1
            return tex

        return self._occupancy.get_or_make(key, make)

    def _tf_texture(self, tf: TransferFunction, unit: float, size: int):
        key = (_tf_key(tf), unit, size)

        def make():
            table = tf.table(size, unit)
            tex = self.ctx.texture((size, 1), 4, table.tobytes(), dtype="f4")
            _clamp_linear(self._mgl, tex)
            self.stats["tf_uploads"] += 1
            return tex, table

        return self._tf_tables.get_or_make(key, make)

    def _preint_texture(self, tf, tf_texture, unit: float, step: float, settings: RenderSettings):
        n = settings.preint_table_size
        defines = preintegrate_defines(settings)
        key = (_tf_key(tf), unit, settings.table_size, n, float(step), defines)

        def make():
            program = self._program("preintegrate", defines)
            tex = self.ctx.texture((n, n), 4, dtype="f4")
            _clamp_linear(self._mgl, tex)
            # kept with its texture: releasing a bound framebuffer leaves moderngl a stale binding
            fbo = self.ctx.framebuffer(color_attachments=[tex])
            _set_uniforms(program, {"u_tf": 1, "u_tf_size": float(settings.table_size),
                                    "u_table_size": float(n), "u_step": float(step)})
            tf_texture.use(1)
            fbo.use()
            self.last_table_ms = self._timed_draw(program)
            self.stats["preint_builds"] += 1
            return tex, fbo

        return self._preint_tables.get_or_make(key, make)[0]

    def _integral_texture(self, tf, table: np.ndarray, unit: float, size: int):
        def make():
            integrals = integral_functions(table).astype(np.float32)
            tex = self.ctx.texture((size, 1), 4, integrals.tobytes(), dtype="f4")
            _clamp_linear(self._mgl, tex)
            self.stats["integral_builds"] += 1
            return tex

        return self._preint_tables.get_or_make((_tf_key(tf), unit, size, "integral"), make)

    def _depth_texture(self, depth: np.ndarray, width: int, height: int):
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != (height, width):
            raise SettingsError(f"depth must have shape (H, W) = {(height, width)}, got {depth.shape}")
        if self._depth is None or self._depth[0] != (width, height):
            if self._depth is not None:
                self._depth[1].release()
            tex = self.ctx.texture((width, height), 1, dtype="f4")
            tex.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            self._depth = ((width, height), tex)
        self._depth[1].write(np.ascontiguousarray(depth[::-1]).tobytes())
        return self._depth[1]


def _tf_key(tf: TransferFunction) -> tuple:
    return tf.key


def _clamp_linear(mgl, tex) -> None:
    tex.filter = (mgl.LINEAR, mgl.LINEAR)
    tex.repeat_x = tex.repeat_y = False


def _set_uniforms(program, values: dict) -> None:
    for name, value in values.items():
        if name in program:  # the compiler drops uniforms a variant does not use
            program[name].value = value


def _write_uniform(program, name: str, array: np.ndarray) -> None:
    if name in program:
        program[name].write(np.ascontiguousarray(array, dtype="f4").tobytes())


def _check_window(window) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in window)
    except (TypeError, ValueError):
        raise SettingsError(f"value window must be two numbers (lo, hi), got {window!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise SettingsError(f"value window must have lo < hi, got {lo:g} .. {hi:g}")
    return lo, hi


def _check_size(size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise SettingsError(f"image size must be two integers W H, got {size!r}") from None
    if not (1 <= width <= MAX_IMAGE_SIZE and 1 <= height <= MAX_IMAGE_SIZE):
        raise SettingsError(f"image size must lie in 1..{MAX_IMAGE_SIZE} per side, got {width} x {height}")
    return width, height
