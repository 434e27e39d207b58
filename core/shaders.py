"""The one cached loader of the GLSL sources in addon/shaders/ (one file per program, shared
pieces pulled in by ``#include "piece.glsl"``).

GLSL 330 has no #include: the loader pastes each piece in place, once per program, between
``#line N S`` directives, where S numbers the file (0 is the program's own file, pieces count
up from 1 in the order they are first included); ``ComposedShader.files`` maps those numbers
back to file names, and :func:`translate_log` turns a compiler's ``S:N`` back into
``file.glsl:line``. Mesa reports source 0 for some errors inside a piece (an undeclared name,
say), so the line numbers carry the file too: file S's line n is numbered S * LINE_BLOCK + n.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from .errors import SettingsError, VolRayError
from .lighting import MAX_LIGHTS
from .settings import MAX_RAYS, RenderSettings

# the distance of a ray that hits nothing (ray.glsl's empty extent is (NO_HIT, -NO_HIT); an
# iso-surface's distance output); GLSL gets it as a #define, as MAX_RAYS and MAX_LIGHTS
NO_HIT = 1e30

SHADER_DIR = Path(__file__).resolve().parent.parent / "addon" / "shaders"
GLSL_VERSION = "#version 330 core"
STAGES = ("vertex", "fragment")
# deeper nesting than this is a cycle the include-once rule did not catch, or a mistake
MAX_INCLUDE_DEPTH = 8
LINE_BLOCK = 10000  # a shader file is shorter than this; see the module docstring
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
# compiler log positions: Mesa "0:12(7):", NVIDIA "0(12) :", AMD / Intel / ANGLE "ERROR: 0:12:"
_LOG_POSITIONS = (re.compile(r"\b(\d+):(\d+)\((\d+)\)"), re.compile(r"\b(\d+)\((\d+)\)"),
                  re.compile(r"\b(\d+):(\d+)\b"))


@dataclass(frozen=True)
class ComposedShader:
    """One stage of one program: the text to compile and the file of each #line source number."""

    text: str
    files: tuple[str, ...]


@cache
def _read(directory: Path, file_name: str) -> str:
    return (directory / file_name).read_text()


def _expand(directory: Path, file_name: str, files: list[str], stack: tuple[str, ...]) -> list[str]:
    number = files.index(file_name)
    lines = _read(directory, file_name).splitlines()
    if len(lines) >= LINE_BLOCK:
        raise VolRayError(f"{file_name}: {len(lines)} lines, more than a shader file may have ({LINE_BLOCK - 1})")
    out = []
    for line_number, line in enumerate(lines, start=1):
        match = _INCLUDE.match(line)
        if match is None:
            out.append(line)
            continue
        piece = match.group(1)
        where = f"{file_name}:{line_number}"
        if piece in stack:
            raise VolRayError(f"{where}: #include cycle {' -> '.join((*stack, piece))}")
        if len(stack) >= MAX_INCLUDE_DEPTH:
            raise VolRayError(f"{where}: #include nested deeper than {MAX_INCLUDE_DEPTH}")
        if not (directory / piece).is_file():
            raise VolRayError(f"{where}: #include \"{piece}\": no such file in {directory}")
        if piece in files:  # include once: a piece two others need is pasted only the first time
            out.append(f"// {piece} already included")
            continue
        files.append(piece)
        out.append(_line_directive(len(files) - 1, 1))
        out.extend(_expand(directory, piece, files, (*stack, piece)))
        out.append(_line_directive(number, line_number + 1))
    return out


def _line_directive(number: int, line: int) -> str:
    """The next line is ``line`` of file ``number``."""
    return f"#line {number * LINE_BLOCK + line} {number}" if number else f"#line {line}"


@cache
def compose(name: str, stage: str, defines: tuple[str, ...] = (),
            directory: Path = SHADER_DIR) -> ComposedShader:
    """One stage of program ``name`` (``directory``/NAME.glsl, addon/shaders/ by default) with
    ``defines`` switched on and its #includes resolved (each piece once per program, wherever
    it sits: a piece belongs inside one stage's #ifdef, or outside both)."""
    if stage not in STAGES:
        raise SettingsError(f"shader stage must be one of {STAGES}, got {stage!r}")
    file_name = f"{name}.glsl"
    if not (directory / file_name).is_file():
        raise SettingsError(f"no shader program {name!r} in {directory}")
    header = [GLSL_VERSION, f"#define {stage.upper()}_SHADER", *(f"#define {d}" for d in defines),
              f"#define MAX_RAYS {MAX_RAYS}", f"#define MAX_LIGHTS {MAX_LIGHTS}", f"#define NO_HIT {NO_HIT:.0e}"]
    files = [file_name]
    body = _expand(directory, file_name, files, (file_name,))
    # '#line 1' (source 0) puts compiler messages on the program file's own line numbers
    return ComposedShader("\n".join([*header, _line_directive(0, 1), *body]) + "\n", tuple(files))


def shader_source(name: str, stage: str, defines: tuple[str, ...] = ()) -> str:
    """The complete source of one stage of program ``name`` with ``defines`` switched on."""
    return compose(name, stage, defines).text


def translate_log(log: str, files: tuple[str, ...]) -> str:
    """A compiler log with each ``source:line`` position replaced by ``file.glsl:line``."""
    def swap(match: re.Match) -> str:
        number, line = divmod(int(match.group(2)), LINE_BLOCK)  # the line says the file
        if number >= len(files):
            return match.group(0)
        return f"{files[number]}:{line}" + (f"({match.group(3)})" if match.lastindex == 3 else "")

    for pattern in _LOG_POSITIONS:  # the first format the log is written in wins
        if pattern.search(log):
            return pattern.sub(swap, log)
    return log


def raycast_defines(settings: RenderSettings) -> tuple[str, ...]:
    """The #defines that select the ray caster variant for ``settings``."""
    defines = ["CLASSIFICATION_" + settings.classification.upper().replace("-", "_"),
               "COMPOSITING_" + settings.compositing.upper()]
    if settings.opacity_mode.first_order:
        defines.append("OPACITY_TAYLOR")
    return tuple(defines)


def preintegrate_defines(settings: RenderSettings) -> tuple[str, ...]:
    return ("OPACITY_TAYLOR",) if settings.opacity_mode.first_order else ()
