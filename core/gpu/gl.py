"""Small helpers every GL part shares: a cache that releases what it evicts, uniform writes that
tolerate variants without a uniform, and the one GL error check."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np

from ..errors import GpuError

NO_ERROR = "GL_NO_ERROR"


class GLCache(OrderedDict):
    """A small least-recently-used cache of GL objects that releases what it evicts."""

    def __init__(self, capacity: int) -> None:
        super().__init__()
        self.capacity = capacity

    def get_or_make(self, key: Hashable, make: Callable[[], object]):
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = make()
        while len(self) > self.capacity:
            release(self.popitem(last=False)[1])
        return value

    def clear(self) -> None:
        for value in self.values():
            release(value)
        super().clear()


def release(obj) -> None:
    """Releases a GL object, a framebuffer with its attachments, or a tuple of them (other items
    of a tuple, such as numpy tables, are left alone)."""
    for item in obj if isinstance(obj, tuple) else (obj,):
        if hasattr(item, "color_attachments") and getattr(item.ctx, "fbo", None) is item:
            # moderngl rebinds its last bound framebuffer after making a new one: a released
            # one would leave GL_INVALID_OPERATION behind, so bind the default one first
            item.ctx.detect_framebuffer(0).use()
        for attachment in getattr(item, "color_attachments", ()):
            attachment.release()
        if hasattr(item, "release"):
            item.release()


def check_gl(ctx, what: str) -> None:
    """Raises GpuError naming ``what`` when the context has recorded a GL error since the last
    check (an out-of-memory upload or draw must never become a silent blank frame)."""
    error = ctx.error
    if error != NO_ERROR:
        raise GpuError(f"{what} failed on the GPU: {error}")


def clamp_linear(tex) -> None:
    """Linear filtering, clamped to the edge: the tables' texel centres sit on their nodes."""
    import moderngl

    tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    tex.repeat_x = tex.repeat_y = False


def set_uniforms(program, values: dict) -> None:
    for name, value in values.items():
        if name in program:  # the compiler drops uniforms a variant does not use
            program[name].value = value


def write_uniform(program, name: str, array: np.ndarray) -> None:
    if name in program:
        program[name].write(np.ascontiguousarray(array, dtype="f4").tobytes())
