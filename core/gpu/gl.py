"""Small helpers every GL part shares: a cache that releases what it evicts, the texture units,
uniform writes that know a variant's optimised-out uniforms from misspelt ones, and the one GL
error check."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np

from ..errors import GpuError

NO_ERROR = "GL_NO_ERROR"
# The texture unit of each sampler uniform, for every program: bind_texture() binds by name.
TEXTURE_UNITS = {"u_volume": 0, "u_tf": 1, "u_table": 2, "u_depth": 3, "u_occupancy": 4,
                 "u_channel_tfs": 5, "u_channel_tables": 6, "u_volume_upper": 7, "u_split_tables": 8, "u_sharp": 9,
                 "u_page_table": 10,
                 # volumes 1 to 3 of a frame of several (core/scene.py; volume 0 is u_volume)
                 "u_scene_volume1": 11, "u_scene_volume2": 12, "u_scene_volume3": 13}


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


def nearest(tex) -> None:
    """Nearest filtering, clamped to the edge: a table read texel by texel."""
    import moderngl

    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False


def _kept(program, name: str) -> bool:
    """Whether ``program`` (core.gpu.programs.Program) kept uniform ``name``; False where the
    compiler dropped it (a variant that does not use it), ValueError where its source declares
    no such uniform (a misspelt name)."""
    if name in program.gl:
        return True
    if name not in program.declared:
        raise ValueError(f"shader {program.name} declares no uniform {name!r}")
    return False


def set_uniforms(program, values: dict) -> None:
    for name, value in values.items():
        if _kept(program, name):
            program.gl[name].value = value


def write_uniform(program, name: str, array: np.ndarray, dtype: str = "f4") -> None:
    """Writes ``array`` (floats, or ``dtype`` "i4" for int uniforms) into uniform ``name``; of
    an array uniform only the elements the compiler kept (a compiler may drop the tail of an
    array a variant never reads)."""
    if not _kept(program, name):
        return
    uniform = program.gl[name]
    data = np.ascontiguousarray(array, dtype=dtype).reshape(-1)
    kept = uniform.array_length * uniform.dimension
    program.gl[name].write(data[:kept].tobytes() if data.size > kept else data.tobytes())


def point_samplers(gl_program) -> None:
    """Points each sampler of a newly compiled moderngl program at its unit (TEXTURE_UNITS), once:
    every sampler has its own unit whether or not a frame binds a texture to it (two samplers of
    different types on one unit fail the draw)."""
    for name, unit in TEXTURE_UNITS.items():
        if name in gl_program:
            gl_program[name].value = unit


def bind_texture(texture, sampler: str) -> None:
    """Binds ``texture`` to the unit of ``sampler`` (TEXTURE_UNITS), where that sampler reads it."""
    texture.use(TEXTURE_UNITS[sampler])
