"""The volume textures: one 3D texture per live Volume, uploaded again only when its version
changes, with the per-brick value ranges that empty-space skipping reads."""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import VolumeFormatError
from ..occupancy import BRICK, brick_ranges
from ..volume import Volume
from .gl import check_gl

# stored dtype -> (moderngl texture dtype, the value a texel of 1.0 stands for)
TEXTURE_DTYPES = {np.dtype(np.uint8): ("f1", 255.0), np.dtype(np.uint16): ("nu2", 65535.0),
                  np.dtype(np.float32): ("f4", 1.0)}


@dataclass
class GpuVolume:
    """What the GPU holds of one volume: its texture, the value a texel of 1.0 stands for, the
    texture's dims (x, y, z) and the brick value ranges (made on first use)."""

    texture: object
    value_scale: float
    dims: tuple[int, int, int]
    version: int
    data: np.ndarray = field(repr=False)
    _ranges: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def brick_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        if self._ranges is None:
            self._ranges = brick_ranges(self.data, BRICK)
        return self._ranges

    @property
    def brick_count(self) -> tuple[float, float, float]:
        return tuple(float(-(-n // BRICK)) for n in self.dims)

    def brick_scale(self, extent) -> tuple[float, float, float]:
        """Box space -> brick index."""
        return tuple(np.array(self.dims) / BRICK / extent)


class VolumeTextures:
    """One GpuVolume per live Volume (by identity and version); dead volumes' textures are
    released on the next upload."""

    def __init__(self, ctx, stats) -> None:
        self.ctx = ctx
        self.stats = stats
        self._entries: dict[int, tuple[weakref.ref, GpuVolume]] = {}

    def get(self, volume: Volume) -> GpuVolume:
        self._drop_dead()
        entry = self._entries.get(id(volume))
        if entry is not None and entry[0]() is volume and entry[1].version == volume.version:
            return entry[1]
        if entry is not None:
            entry[1].texture.release()
            del self._entries[id(volume)]
        uploaded = self._upload(volume)
        self._entries[id(volume)] = (weakref.ref(volume), uploaded)
        return uploaded

    def _upload(self, volume: Volume) -> GpuVolume:
        import moderngl

        dtype = volume.data.dtype.newbyteorder("=")
        gl_dtype, scale = TEXTURE_DTYPES[dtype]
        limit = self.ctx.info.get("GL_MAX_3D_TEXTURE_SIZE", 2048)
        if max(volume.dims) > limit:
            raise VolumeFormatError(volume.name, f"dims {volume.dims} exceed this GPU's 3D texture limit {limit}")
        data = np.ascontiguousarray(volume.data, dtype=dtype)
        if dtype.kind == "f" and not np.isfinite(data).all():
            lo, hi = volume.stored_window
            data = np.nan_to_num(data, nan=lo, posinf=hi, neginf=lo)
        try:
            tex = self.ctx.texture3d(volume.dims, 1, data, dtype=gl_dtype, alignment=1)
        except moderngl.Error as e:
            raise VolumeFormatError(volume.name, f"cannot upload {volume.dims} {dtype} to the GPU: {e}") from None
        check_gl(self.ctx, f"uploading {volume.name} ({volume.dims[0]} x {volume.dims[1]} x {volume.dims[2]})")
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False  # clamp to edge, as the reference
        self.stats["volume_uploads"] += 1
        return GpuVolume(tex, scale, tuple(volume.dims), volume.version, data)

    def _drop_dead(self) -> None:
        for key, (ref, uploaded) in list(self._entries.items()):
            if ref() is None:
                uploaded.texture.release()
                del self._entries[key]

    def release(self) -> None:
        for _, uploaded in self._entries.values():
            uploaded.texture.release()
        self._entries.clear()
