"""The program library: compiled shader programs by (name, defines), their vertex arrays, and
the clock that times one full-screen draw."""

from __future__ import annotations

import time

from ..errors import VolRayError
from ..shaders import compose, translate_log
from .gl import check_gl

SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software")


class ProgramLibrary:
    """Compiles each program variant once per context and draws full-screen triangles with it."""

    def __init__(self, ctx, stats) -> None:
        self.ctx = ctx
        self.stats = stats
        self._programs: dict = {}
        self._vertex_arrays: dict = {}
        self._timer = ctx.query(time=True)
        self.renderer_name = ctx.info.get("GL_RENDERER", "unknown")
        # llvmpipe's timer queries close before its rasterizer threads run: time it by the clock
        self.software = any(k in self.renderer_name.lower() for k in SOFTWARE_RENDERERS)
        self.timing_method = ("wall clock around glFinish (software renderer)" if self.software
                              else "GL timer query")

    def get(self, name: str, defines: tuple[str, ...] = ()):
        """Program ``name`` (addon/shaders/NAME.glsl) with ``defines``, compiled on first use."""
        import moderngl

        key = (name, defines)
        if key not in self._programs:
            vertex, fragment = compose(name, "vertex", defines), compose(name, "fragment", defines)
            try:
                self._programs[key] = self.ctx.program(vertex_shader=vertex.text, fragment_shader=fragment.text)
            except moderngl.Error as e:
                # the vertex and fragment stage number their files alike up to the pieces
                # only one of them includes: name both tables' files where they differ
                files = fragment.files if "fragment" in str(e).lower() else vertex.files
                raise VolRayError(f"shader {name} {defines} failed to compile: "
                                  f"{translate_log(str(e), files)}") from None
            self.stats["compiles"] += 1
        return self._programs[key]

    def draw(self, program, what: str = "draw") -> float:
        """Draws the full-screen triangle into the bound framebuffer; returns its GPU time in ms
        (see ``timing_method``). Raises GpuError naming ``what`` on a GL error."""
        import moderngl

        key = id(program)
        if key not in self._vertex_arrays:
            self._vertex_arrays[key] = self.ctx.vertex_array(program, [])
        vertex_array = self._vertex_arrays[key]
        if self.software:
            start = time.perf_counter()
            vertex_array.render(moderngl.TRIANGLES, vertices=3)
            self.ctx.finish()
            elapsed = (time.perf_counter() - start) * 1e3
        else:
            with self._timer:
                vertex_array.render(moderngl.TRIANGLES, vertices=3)
            elapsed = self._timer.elapsed / 1e6
        check_gl(self.ctx, what)
        return elapsed

    def release(self) -> None:
        for vertex_array in self._vertex_arrays.values():
            vertex_array.release()
        for program in self._programs.values():
            program.release()
        self._vertex_arrays.clear()
        self._programs.clear()
        self._timer = None
