"""Render targets: the ray caster's own RGBA32F framebuffers by size, and the depth texture of
opaque geometry that rays stop at."""

from __future__ import annotations

import numpy as np

from ..errors import SettingsError
from .gl import GLCache, check_gl

MAX_IMAGE_SIZE = 16384  # per side, the documented maximum
TARGET_CACHE_SIZE = 2
DEPTH_UNIT = 3  # the texture unit the ray caster reads depth from


class RenderTargets:
    def __init__(self, ctx) -> None:
        self.ctx = ctx
        self._targets = GLCache(TARGET_CACHE_SIZE)
        self._depth = None
        self._depth_size: tuple[int, int] | None = None

    def get(self, size: tuple[int, int]):
        """The RGBA32F framebuffer of ``size`` (W, H), cached."""
        width, height = check_size(size)
        return self._targets.get_or_make((width, height), lambda: self._make(width, height))

    def _make(self, width: int, height: int):
        tex = self.ctx.texture((width, height), 4, dtype="f4")
        fbo = self.ctx.framebuffer(color_attachments=[tex])
        check_gl(self.ctx, f"allocating a {width} x {height} RGBA32F render target")
        return fbo

    def bind_depth(self, depth: np.ndarray, width: int, height: int) -> None:
        """Uploads ``depth`` (H, W), row 0 at the top, and binds it to DEPTH_UNIT."""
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
        self._depth.use(DEPTH_UNIT)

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
