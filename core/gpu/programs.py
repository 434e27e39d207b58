"""The program library: compiled shader programs by (name, defines, folders), their vertex
arrays, and the clock that times one full-screen draw."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import VolRayError
from ..shaders import SHIPPED, compose, translate_log
from .gl import check_gl, point_samplers

SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software")
_STRUCT = re.compile(r"\bstruct\s+(\w+)\s*\{([^}]*)\}")
_UNIFORM = re.compile(r"^\s*uniform\s+(\w+)\s+([^;]+);", re.MULTILINE)
_COMMENT = re.compile(r"//[^\n]*")


@dataclass(eq=False)
class Program:
    """A compiled program and the uniforms its source declares, by the names moderngl gives
    them (a struct uniform's members as NAME.member), whether or not the compiler kept them."""

    name: str
    gl: object  # the moderngl.Program
    declared: frozenset[str]


def declared_uniforms(text: str) -> frozenset[str]:
    """The uniform names a composed source declares, in every #ifdef branch: a variant's
    compiler drops those it does not use, which is no error; a name outside these is one."""
    text = _COMMENT.sub("", text)
    structs = {name: [member.split("[")[0].split()[-1] for member in body.split(";") if member.strip()]
               for name, body in _STRUCT.findall(text)}
    names = set()
    for type_name, declarators in _UNIFORM.findall(text):
        for declarator in declarators.split(","):
            name = declarator.split("[")[0].strip()
            names.update([f"{name}.{member}" for member in structs[type_name]] if type_name in structs else [name])
    return frozenset(names)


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

    def get(self, name: str, defines: tuple[str, ...] = (), folders: tuple[Path, ...] = SHIPPED) -> Program:
        """Program ``name`` (NAME.glsl, found in ``folders``: addon/shaders/ by default) with
        ``defines``, compiled on first use."""
        import moderngl

        key = (name, defines, folders)
        if key not in self._programs:
            vertex, fragment = compose(name, "vertex", defines, folders), compose(name, "fragment", defines, folders)
            try:
                compiled = self.ctx.program(vertex_shader=vertex.text, fragment_shader=fragment.text)
            except moderngl.Error as e:
                # the vertex and fragment stage number their files alike up to the pieces
                # only one of them includes: name both tables' files where they differ
                files = fragment.files if "fragment" in str(e).lower() else vertex.files
                raise VolRayError(f"shader {name} {defines} failed to compile: "
                                  f"{translate_log(str(e), files)}") from None
            point_samplers(compiled)
            self._programs[key] = Program(name, compiled, declared_uniforms(vertex.text) | declared_uniforms(fragment.text))
            self.stats["compiles"] += 1
        return self._programs[key]

    def draw(self, program: Program, what: str = "draw") -> float:
        """Draws the full-screen triangle into the bound framebuffer; returns its GPU time in ms
        (see ``timing_method``). Raises GpuError naming ``what`` on a GL error."""
        import moderngl

        key = id(program)
        if key not in self._vertex_arrays:
            self._vertex_arrays[key] = self.ctx.vertex_array(program.gl, [])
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
            program.gl.release()
        self._vertex_arrays.clear()
        self._programs.clear()
        self._timer = None
