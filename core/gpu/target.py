"""Render targets: the ray caster's own RGBA32F framebuffers by size (with a second, R32F
attachment for the iso-surface's hit distances where asked), and the depth texture of opaque
geometry that rays stop at."""

from __future__ import annotations

import numpy as np

from ..errors import GpuError, SettingsError
from ..limits import describe_bytes
from .gl import GLCache, bind_texture, check_gl, release
from .memory import GpuMemory

MAX_IMAGE_SIZE = 16384  # per side, the documented maximum
TARGET_CACHE_SIZE = 2
TARGET_TEXEL_BYTES = 16  # RGBA32F
DEPTH_TEXEL_BYTES = 4


def target_bytes(width: int, height: int, with_depth: bool = False) -> int:
    return width * height * (TARGET_TEXEL_BYTES + (DEPTH_TEXEL_BYTES if with_depth else 0))


class RenderTargets:
    def __init__(self, ctx, memory: GpuMemory) -> None:
        self.ctx = ctx
        self.memory = memory
        self._targets = GLCache(TARGET_CACHE_SIZE)
        self._depth = None
        self._depth_size: tuple[int, int] | None = None

    def get(self, size: tuple[int, int], with_depth: bool = False):
        """The RGBA32F framebuffer of ``size`` (W, H), cached; ``with_depth``: with an R32F
        second attachment (the iso-surface's distances)."""
        width, height = check_size(size)
        return self._targets.get_or_make((width, height, with_depth),
                                         lambda: self._make(width, height, with_depth))

    def check(self, width: int, height: int, with_depth: bool = False) -> None:
        """Raises GpuError naming the size and the limit where this GPU cannot hold a
        ``width`` x ``height`` target: beyond its texture or viewport size, or the budget."""
        info = self.ctx.info
        side = min(info.get("GL_MAX_TEXTURE_SIZE", MAX_IMAGE_SIZE), info.get("GL_MAX_RENDERBUFFER_SIZE", MAX_IMAGE_SIZE))
        viewport = info.get("GL_MAX_VIEWPORT_DIMS", (MAX_IMAGE_SIZE, MAX_IMAGE_SIZE))
        if width > min(side, viewport[0]) or height > min(side, viewport[1]):
            raise GpuError(f"a {width} x {height} image exceeds this GPU's limits: textures up to {side} per side, "
                           f"viewports up to {viewport[0]} x {viewport[1]}")
        nbytes = target_bytes(width, height, with_depth)
        if not self.memory.fits(nbytes):
            raise GpuError(f"a {width} x {height} RGBA32F render target ({describe_bytes(nbytes)}) does not fit "
                           f"{self.memory.describe()}")

    def _make(self, width: int, height: int, with_depth: bool):
        import moderngl

        self.check(width, height, with_depth)
        what = f"allocating a {width} x {height} RGBA32F{' + R32F' if with_depth else ''} render target"
        textures = []
        try:
            textures.append(self.ctx.texture((width, height), 4, dtype="f4"))
            if with_depth:
                textures.append(self.ctx.texture((width, height), 1, dtype="f4"))
            fbo = self.ctx.framebuffer(color_attachments=textures)
        except moderngl.Error as e:  # out of memory, or 'framebuffer is not complete'
            for tex in textures:
                tex.release()
            # within the limits and the budget, yet refused: the budget is above what it can hold
            raise GpuError(f"{what} ({describe_bytes(target_bytes(width, height, with_depth))}): the GPU "
                           f"refused it ({e}) within {self.memory.describe()}; render smaller or lower "
                           f"the budget") from None
        try:
            check_gl(self.ctx, what)
        except GpuError:
            release(fbo)
            raise
        return fbo

    def bind_depth(self, depth: np.ndarray, width: int, height: int) -> None:
        """Uploads ``depth`` (H, W), row 0 at the top, and binds it for ray.glsl's u_depth."""
        import moderngl

        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != (height, width):
            raise SettingsError(f"depth must have shape (H, W) = {(height, width)}, got {depth.shape}")
        if self._depth is None or self._depth_size != (width, height):
            if self._depth is not None:
                self._depth.release()
            self._depth = self.ctx.texture((width, height), 1, dtype="f4")
            self._depth.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._depth_size = (width, height)
        self._depth.write(np.ascontiguousarray(depth[::-1]).tobytes())
        check_gl(self.ctx, f"uploading the {width} x {height} depth texture")
        bind_texture(self._depth, "u_depth")

    def release(self) -> None:
        self._targets.clear()
        if self._depth is not None:
            self._depth.release()
            self._depth = self._depth_size = None


def check_size(size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise SettingsError(f"image size must be two integers W H, got {size!r}") from None
    if not (1 <= width <= MAX_IMAGE_SIZE and 1 <= height <= MAX_IMAGE_SIZE):
        raise SettingsError(f"image size must lie in 1..{MAX_IMAGE_SIZE} per side, got {width} x {height}")
    return width, height
