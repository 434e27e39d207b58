"""The GPU memory budget: how many bytes of textures and framebuffers one ray caster may ask
for. Where the driver reports its free memory (GL_NVX_gpu_memory_info, GL_ATI_meminfo) the
budget is a share of it; elsewhere (llvmpipe, Apple) the default, unless the caller or
``VOLRAY_GPU_MEMORY_BUDGET`` (bytes, or with a K/M/G/T suffix) says otherwise."""

from __future__ import annotations

import ctypes
import os
import sys

from ..errors import SettingsError
from ..limits import describe_bytes, parse_bytes

GPU_BUDGET_ENV = "VOLRAY_GPU_MEMORY_BUDGET"
DEFAULT_GPU_MEMORY_BUDGET = 4 << 30  # where neither the caller, the environment nor the driver says
REPORTED_FRACTION = 0.8  # of the free memory a driver reports: the compositor and others share it
# glGetIntegerv names, values in KiB
GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX = 0x9049
TEXTURE_FREE_MEMORY_ATI = 0x87FC  # four values: the first is the free total
_GL_LIBRARIES = {"win32": ("opengl32",), "darwin": ()}.get(sys.platform, ("libOpenGL.so.0", "libGL.so.1"))


def reported_free_memory(ctx) -> int | None:
    """Bytes of GPU memory the driver reports free, or None where it has no such extension."""
    extensions = ctx.extensions
    if "GL_NVX_gpu_memory_info" in extensions:
        values = _get_integers(GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX, 1)
    elif "GL_ATI_meminfo" in extensions:
        values = _get_integers(TEXTURE_FREE_MEMORY_ATI, 4)
    else:
        return None
    return values[0] * 1024 if values and values[0] > 0 else None


def _get_integers(name: int, count: int) -> list[int] | None:
    """glGetIntegerv on the current context (moderngl has no generic glGet)."""
    for library in _GL_LIBRARIES:
        try:
            gl = ctypes.CDLL(library)
        except OSError:
            continue
        values = (ctypes.c_int * count)()
        gl.glGetIntegerv(ctypes.c_uint(name), values)
        return list(values)
    return None


class GpuMemory:
    """The budget one ray caster checks each allocation against."""

    def __init__(self, ctx, budget: int | None = None) -> None:
        if budget is not None and not (isinstance(budget, int) and not isinstance(budget, bool) and budget > 0):
            raise SettingsError(f"gpu_memory_budget must be a positive number of bytes, got {budget!r}")
        self.ctx = ctx
        self.override = budget

    def budget(self) -> tuple[int, str]:
        """The budget in bytes, and where it comes from (for messages)."""
        if self.override is not None:
            return self.override, "gpu_memory_budget"
        if os.environ.get(GPU_BUDGET_ENV):
            return parse_bytes(os.environ[GPU_BUDGET_ENV], GPU_BUDGET_ENV), GPU_BUDGET_ENV
        free = reported_free_memory(self.ctx)
        if free is not None:
            return int(free * REPORTED_FRACTION), f"{REPORTED_FRACTION:.0%} of the free memory the driver reports"
        return DEFAULT_GPU_MEMORY_BUDGET, f"the default (set {GPU_BUDGET_ENV} to change it)"

    def describe(self) -> str:
        nbytes, source = self.budget()
        return f"the GPU memory budget of {describe_bytes(nbytes)} ({source})"

    def fits(self, nbytes: int) -> bool:
        return nbytes <= self.budget()[0]
