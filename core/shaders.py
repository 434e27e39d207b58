"""The one cached loader of the GLSL sources in addon/shaders/ (one file per program, shared
pieces pulled in by ``#include "piece.glsl"``), and of the benchmark's in core/bench/shaders/.

:func:`shader_folder` is the one place that knows where those folders are. A program is
composed from an ordered tuple of folders: each file comes from the first one that holds it,
so a build that instruments a program (:class:`Instrumentation`, the benchmark's) puts its
folder first and its files replace the shipped ones of the same name.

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
# the ray caster's switch for the rays of a pixel that march only where ray 0 met something
COHERENCE = "COHERENCE"
# the ray caster's switch for the code of empty-space skipping (compiled out where it is off)
EMPTY_SKIPPING = "EMPTY_SKIPPING"

# The folders of GLSL sources, relative to the folder that holds the core package: the
# repository root in a checkout, the extension's root in its zip (addon/ and core/ side by
# side in both). The zip leaves core/bench out, and with it the benchmark's folder.
SHADER_FOLDERS = {"shipped": ("addon", "shaders"), "bench": ("core", "bench", "shaders")}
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


def shader_folder(which: str = "shipped") -> Path:
    """The folder of GLSL sources ``which`` names (SHADER_FOLDERS): "shipped" (addon/shaders/)
    or "bench" (core/bench/shaders/, in a checkout only)."""
    if which not in SHADER_FOLDERS:
        raise SettingsError(f"shader folder must be one of {', '.join(SHADER_FOLDERS)}; got {which!r}")
    folder = Path(__file__).resolve().parent.parent.joinpath(*SHADER_FOLDERS[which])
    if not folder.is_dir():
        why = " (the extension leaves core/bench out)" if which == "bench" else ""
        raise VolRayError(f"no {which} shaders: {folder} is not a folder{why}")
    return folder


SHADER_DIR = shader_folder()
SHIPPED = (SHADER_DIR,)  # the folders a shipped program is composed from


@dataclass(frozen=True)
class Instrumentation:
    """A build of a program for measuring it, never shipped: extra #defines and a folder whose
    files the loader finds before the shipped ones (core/bench/shaders/: its march_hooks.glsl,
    its own programs)."""

    defines: tuple[str, ...]
    folder: Path

    @property
    def folders(self) -> tuple[Path, ...]:
        return (self.folder, *SHIPPED)


def find_shader(file_name: str, folders: tuple[Path, ...] = SHIPPED) -> Path | None:
    """The file ``file_name`` in the first of ``folders`` that holds it, else None."""
    for folder in folders:
        if (folder / file_name).is_file():
            return folder / file_name
    return None


@cache
def _read(path: Path) -> str:
    return path.read_text()


def _expand(folders: tuple[Path, ...], file_name: str, files: list[str], stack: tuple[str, ...]) -> list[str]:
    number = files.index(file_name)
    lines = _read(find_shader(file_name, folders)).splitlines()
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
        if find_shader(piece, folders) is None:
            raise VolRayError(f"{where}: #include \"{piece}\": no such file in {_named(folders)}")
        if piece in files:  # include once: a piece two others need is pasted only the first time
            out.append(f"// {piece} already included")
            continue
        files.append(piece)
        out.append(_line_directive(len(files) - 1, 1))
        out.extend(_expand(folders, piece, files, (*stack, piece)))
        out.append(_line_directive(number, line_number + 1))
    return out


def _line_directive(number: int, line: int) -> str:
    """The next line is ``line`` of file ``number``."""
    return f"#line {number * LINE_BLOCK + line} {number}" if number else f"#line {line}"


def _named(folders: tuple[Path, ...]) -> str:
    return " or ".join(str(folder) for folder in folders)


@cache
def compose(name: str, stage: str, defines: tuple[str, ...] = (),
            folders: tuple[Path, ...] = SHIPPED) -> ComposedShader:
    """One stage of program ``name`` (NAME.glsl, found in ``folders``: addon/shaders/ by
    default) with ``defines`` switched on and its #includes resolved (each piece once per
    program, wherever it sits: a piece belongs inside one stage's #ifdef, or outside both)."""
    if stage not in STAGES:
        raise SettingsError(f"shader stage must be one of {STAGES}, got {stage!r}")
    file_name = f"{name}.glsl"
    if find_shader(file_name, folders) is None:
        raise SettingsError(f"no shader program {name!r} in {_named(folders)}")
    header = [GLSL_VERSION, f"#define {stage.upper()}_SHADER", *(f"#define {d}" for d in defines),
              f"#define MAX_RAYS {MAX_RAYS}", f"#define MAX_LIGHTS {MAX_LIGHTS}", f"#define NO_HIT {NO_HIT:.0e}"]
    files = [file_name]
    body = _expand(folders, file_name, files, (file_name,))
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
    if settings.coherence and settings.rays > 1:  # ray 0's extent is kept only for rays after it
        defines.append(COHERENCE)
    if settings.empty_skipping:
        defines.append(EMPTY_SKIPPING)
    return tuple(defines)


def preintegrate_defines(settings: RenderSettings) -> tuple[str, ...]:
    return ("OPACITY_TAYLOR",) if settings.opacity_mode.first_order else ()
