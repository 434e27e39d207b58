"""The volume textures: one 3D texture per live Volume, uploaded again only when its version
changes, with the per-brick value ranges that empty-space skipping reads. A volume the GPU
cannot hold (its memory budget, its 3D texture size) is uploaded at the finest level of detail
that fits (core/gpu/lod.py), with one VolRayWarning, or refused with a GpuError.

Tricubic filtering (``cubic=True``) reads another texture of the same volume: the float32
B-spline coefficients of core.tricubic.bspline_coefficients (4 bytes a voxel, charged to the
GPU budget like any texture), in stored units, so its value_scale is 1.

Lit trilinear frames read a third: core.gradient's four 16-bit channels a voxel (the value and
its central differences, 8 bytes a voxel), so that a lit sample is one fetch.

A volume of 2..MAX_GPU_CHANNELS channels is a texture of up to LANE_CHANNELS components (RG,
RGB, RGBA) and, for more, a second one for the rest (``upper``), the plain values only
(multi-channel frames are trilinear and unlit); its brick ranges are per channel, (z, y, x, C)."""

from __future__ import annotations

import warnings
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import GpuError, SettingsError, VolRayWarning
from ..gradient import CHANNELS, TEXEL_BYTES, TEXEL_DTYPE, GradientCode, gradient_texels
from ..limits import describe_bytes
from ..occupancy import BRICK, brick_ranges
from ..tricubic import bspline_coefficients
from ..volume import Volume
from .gl import check_gl
from .lod import downsample, level_dims, level_spacing, texture_bytes
from .memory import GpuMemory

# stored dtype -> (moderngl texture dtype, the value a texel of 1.0 stands for)
TEXTURE_DTYPES = {np.dtype(np.uint8): ("f1", 255.0), np.dtype(np.uint16): ("nu2", 65535.0),
                  np.dtype(np.float32): ("f4", 1.0)}
# what a texture of a volume holds: its values, tricubic coefficients, or values and gradients
FORMS = ("scalar", "cubic", "lit")
# the channels one texture holds (its components), and the most the GPU renders (in two textures)
LANE_CHANNELS = 4
MAX_GPU_CHANNELS = 2 * LANE_CHANNELS


@dataclass
class GpuVolume:
    """What the GPU holds of one volume: its texture, the value a texel of 1.0 stands for, the
    texture's dims (x, y, z), its level of detail (0: full resolution) and the brick value
    ranges (made on first use). form: what the texels hold (FORMS); a lit texture's stored
    value is value_offset + texel * value_scale, and its gradients read back as gradient_code
    says."""

    texture: object
    value_scale: float
    dims: tuple[int, int, int]
    version: int
    level: int
    data: np.ndarray = field(repr=False)
    form: str = "scalar"
    warning: str | None = None  # what was lost: the level-of-detail message of its upload
    value_offset: float = 0.0
    gradient_code: GradientCode | None = None
    upper: object | None = None  # channels LANE_CHANNELS.. of a volume of more
    brick: int = BRICK  # voxels a side of the bricks of brick_ranges (a brick pool's: core.bricks)
    _ranges: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def release(self) -> None:
        for texture in (self.texture, self.upper):
            if texture is not None:
                texture.release()

    @property
    def brick_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        if self._ranges is None:
            self._ranges = brick_ranges(self.data, self.brick)
        return self._ranges

    @property
    def cubic(self) -> bool:
        return self.form == "cubic"

    def gradient_uniforms(self, extent) -> dict[str, object]:
        """How reconstruct.glsl decodes a lit texel's rgb into d(texel value) per box unit:
        (rgb - u_gradient_zero) * u_gradient_scale, per axis."""
        voxel = np.asarray(extent, dtype=np.float64) / np.array(self.dims)
        code = self.gradient_code
        scale = [code.decode_scale(k) / self.value_scale / voxel[k] for k in range(3)]
        return {"u_gradient_zero": code.zero_level(), "u_gradient_scale": tuple(scale)}

    @property
    def brick_count(self) -> tuple[float, float, float]:
        return tuple(float(-(-n // self.brick)) for n in self.dims)

    def brick_scale(self, extent) -> tuple[float, float, float]:
        """Box space -> brick index."""
        return tuple(np.array(self.dims) / self.brick / extent)


class VolumeTextures:
    """One GpuVolume per live Volume and form (by identity and version), or per texture slot
    and form where volumes share one (Volume.texture_slot: a series' steps), whose texture the
    next volume's upload rewrites in place where dims and type match; dead volumes' textures
    are released on the next upload."""

    def __init__(self, ctx, stats, memory: GpuMemory, allow_downsample: bool = True) -> None:
        self.ctx = ctx
        self.stats = stats
        self.memory = memory
        self.allow_downsample = allow_downsample
        self._entries: dict[tuple[int, str], tuple[weakref.ref, GpuVolume]] = {}

    def get(self, volume: Volume, reserve: int = 0, form: str = "scalar") -> GpuVolume:
        """The volume's texture of ``form`` (FORMS); ``reserve``: bytes the frame needs beside
        it (tables, target), counted against the budget when it is uploaded."""
        if form not in FORMS:
            raise SettingsError(f"a volume texture's form is one of {', '.join(FORMS)}, got {form!r}")
        self._drop_dead()
        key = (id(volume) if volume.texture_slot is None else volume.texture_slot, form)
        entry = self._entries.get(key)
        if entry is not None and entry[0]() is volume and entry[1].version == volume.version:
            return entry[1]
        reuse = None
        if entry is not None:
            del self._entries[key]
            # a series' steps take turns in one texture (one lane: a volume of up to 4 channels)
            reuse = entry[1].texture if volume.texture_slot is not None and entry[1].upper is None else None
            if reuse is None:
                entry[1].release()
        uploaded = self._upload(volume, reserve, form, reuse)
        self._entries[key] = (weakref.ref(volume), uploaded)
        return uploaded

    def warnings_of(self, volume: Volume) -> list[str]:
        """The warnings of the textures held for ``volume`` (a reduced level of detail), without
        uploading anything: front ends on other threads report them (Python's warning filters
        are process-wide, so they cannot be caught per thread)."""
        return [uploaded.warning for ref, uploaded in self._entries.values()
                if ref() is volume and uploaded.version == volume.version and uploaded.warning]

    def choose_level(self, volume: Volume, reserve: int = 0, form: str = "scalar") -> int:
        """The finest level of detail of ``volume``'s texture of ``form`` that fits the budget
        beside ``reserve`` bytes and the 3D texture size; raises GpuError where none does, or
        where it would have to be coarser than level 0 and downsampling is off."""
        dtype = _texel_dtype(volume, form)
        side_limit = self.ctx.info.get("GL_MAX_3D_TEXTURE_SIZE", 2048)
        budget, _ = self.memory.budget()
        level = 0
        while True:
            dims = level_dims(volume.dims, level)
            if max(dims) <= side_limit and texture_bytes(dims, dtype) + reserve <= budget:
                return level
            if level == 0 and not self.allow_downsample:
                raise GpuError(f"{volume.name}: {_describe(volume.dims, dtype)} does not fit the GPU: "
                               f"{self._limits(side_limit, reserve)} (downsampling is off)")
            if max(dims) == 1:
                raise GpuError(f"{volume.name}: not even one voxel fits the GPU: {self._limits(side_limit, reserve)}")
            level += 1

    def _limits(self, side_limit: int, reserve: int) -> str:
        return (f"3D textures up to {side_limit} per side, {self.memory.describe()}, of which the tables "
                f"and render target take {describe_bytes(reserve)}")

    def _upload(self, volume: Volume, reserve: int, form: str, reuse=None) -> GpuVolume:
        """The texture of ``volume``: ``reuse`` (a texture of the same slot) rewritten where its
        size, components and type fit, else a new one (``reuse`` released)."""
        import moderngl

        dtype = volume.data.dtype.newbyteorder("=")
        cubic = form == "cubic"
        channels = volume.channel_count
        if channels > 1 and form != "scalar":
            raise SettingsError(f"{volume.name}: a volume of {channels} channels has plain values only on the GPU "
                                f"(no {FORM_NAMES[form].strip()})")
        if channels > MAX_GPU_CHANNELS:
            raise SettingsError(f"{volume.name}: the GPU renders volumes of up to {MAX_GPU_CHANNELS} channels, "
                                f"this one has {channels}")
        gl_dtype, scale = TEXTURE_DTYPES[np.dtype(np.float32) if cubic else dtype]
        level = self.choose_level(volume, reserve, form)
        data = np.ascontiguousarray(volume.data, dtype=dtype)
        if dtype.kind == "f" and not np.isfinite(data).all():
            lo, hi = volume.stored_window
            data = np.nan_to_num(data, nan=lo, posinf=hi, neginf=lo)
        dims = tuple(volume.dims)
        warning = None
        if level:
            data = downsample(data, level, volume.name)
            dims = level_dims(volume.dims, level)
            spacing = ", ".join(f"{v:g}" for v in level_spacing(volume.spacing, volume.dims, level))
            texel = _texel_dtype(volume, form)  # what the texture holds: a lit one 8 bytes a voxel
            warning = (f"{volume.name}: {_describe(volume.dims, texel)}{FORM_NAMES[form]} does not fit "
                       f"{self.memory.describe()}: rendering level of detail {level}, {_describe(dims, texel)}, "
                       f"spacing {spacing}")
            warnings.warn(warning, VolRayWarning, stacklevel=6)  # at the caller of Raycaster.render
            self.stats["downsampled_uploads"] += 1
        components, offset, code = channels, 0.0, None
        if cubic:
            texels = bspline_coefficients(data, volume.name).astype(np.float32)
        elif form == "lit":
            texels, code = gradient_texels(data, volume.name)
            offset, scale = code.value_offset, code.value_scale
            gl_dtype, components = "nu2", CHANNELS
        else:
            texels = data
        what = f"uploading {volume.name} ({_describe(dims, _texel_dtype(volume, form))}{FORM_NAMES[form]})"
        lanes = [texels] if components <= LANE_CHANNELS else [np.ascontiguousarray(texels[..., :LANE_CHANNELS]),
                                                              np.ascontiguousarray(texels[..., LANE_CHANNELS:])]
        fits = reuse is not None and len(lanes) == 1 and (tuple(reuse.size), reuse.components, reuse.dtype) == (
            tuple(dims), components, gl_dtype)
        if reuse is not None and not fits:
            reuse.release()
        made: list = []
        try:
            if fits:
                made.append(reuse)
                reuse.write(np.ascontiguousarray(texels), alignment=1)
                self.stats["texture_rewrites"] += 1
            else:
                for lane in lanes:
                    count = 1 if lane.ndim == 3 else lane.shape[-1]
                    made.append(self.ctx.texture3d(dims, count, lane, dtype=gl_dtype, alignment=1))
            check_gl(self.ctx, what)
        except (moderngl.Error, GpuError) as e:
            for tex in made:
                tex.release()
            raise GpuError(f"{what}: {e}") if isinstance(e, moderngl.Error) else e from None
        for tex in made:
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False  # clamp to edge, as the reference
        self.stats["volume_uploads"] += 1
        if form in FORM_UPLOADS:
            self.stats[FORM_UPLOADS[form]] += 1
        return GpuVolume(made[0], scale, dims, volume.version, level, data, form=form, warning=warning,
                         value_offset=offset, gradient_code=code, upper=made[1] if len(made) > 1 else None)

    def _drop_dead(self) -> None:
        for key, (ref, uploaded) in list(self._entries.items()):
            if ref() is None:
                uploaded.release()
                del self._entries[key]

    def release(self) -> None:
        for _, uploaded in self._entries.values():
            uploaded.release()
        self._entries.clear()


FORM_NAMES = {"scalar": "", "cubic": " tricubic coefficients", "lit": " values and gradients"}
# stats: "volume_uploads" counts every upload; these the forms other than the plain values
FORM_UPLOADS = {"cubic": "coefficient_uploads", "lit": "gradient_uploads"}


def _texel_dtype(volume: Volume, form: str) -> np.dtype:
    """One texel of ``form``, as a dtype whose size is its bytes."""
    if form == "cubic":
        return np.dtype(np.float32)
    if form == "lit":
        return np.dtype((np.void, TEXEL_BYTES))
    base = volume.data.dtype.newbyteorder("=")
    return base if volume.channel_count == 1 else np.dtype((base, volume.channel_count))


def _describe(dims, dtype) -> str:
    dtype = np.dtype(dtype)
    if dtype.subdtype is not None:
        label = f"{dtype.shape[0]} x {dtype.base.name}"
    else:
        label = f"{CHANNELS} x {TEXEL_DTYPE.name}" if dtype.kind == "V" else dtype.name
    return f"{' x '.join(str(n) for n in dims)} {label} ({describe_bytes(texture_bytes(dims, dtype))})"
