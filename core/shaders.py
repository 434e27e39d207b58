"""The one cached loader of the GLSL sources in addon/shaders/ (one file per program)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from .errors import SettingsError
from .settings import RenderSettings

SHADER_DIR = Path(__file__).resolve().parent.parent / "addon" / "shaders"
GLSL_VERSION = "#version 330 core"
STAGES = ("vertex", "fragment")


@cache
def _read(name: str) -> str:
    path = SHADER_DIR / f"{name}.glsl"
    if not path.is_file():
        raise SettingsError(f"no shader program {name!r} in {SHADER_DIR}")
    return path.read_text()


@cache
def shader_source(name: str, stage: str, defines: tuple[str, ...] = ()) -> str:
    """The complete source of one stage of program ``name`` with ``defines`` switched on."""
    if stage not in STAGES:
        raise SettingsError(f"shader stage must be one of {STAGES}, got {stage!r}")
    header = [GLSL_VERSION, f"#define {stage.upper()}_SHADER"] + [f"#define {d}" for d in defines]
    # '#line 1' keeps compiler messages on the file's own line numbers
    return "\n".join(header) + "\n#line 1\n" + _read(name)


def raycast_defines(settings: RenderSettings) -> tuple[str, ...]:
    """The #defines that select the ray caster variant for ``settings``."""
    defines = ["CLASSIFICATION_" + settings.classification.upper().replace("-", "_"),
               "COMPOSITING_" + settings.compositing.upper()]
    if settings.opacity == "taylor":
        defines.append("OPACITY_TAYLOR")
    return tuple(defines)


def preintegrate_defines(settings: RenderSettings) -> tuple[str, ...]:
    return ("OPACITY_TAYLOR",) if settings.opacity == "taylor" else ()
