"""The ray caster's lighting, filter and iso-surface variants: which #defines they switch on
(on top of core.shaders.raycast_defines) and the checks of their arguments."""

from __future__ import annotations

from ..cuts import Cuts, glsl_defines
from ..errors import SettingsError
from ..lighting import Shading
from ..tricubic import FILTERS

SHADING = "SHADING"
FILTER_CUBIC = "FILTER_CUBIC"
COMPOSITING_ISO = "COMPOSITING_ISO"
GRADIENT_TEXELS = "GRADIENT_TEXELS"


def lit(shading: Shading | None) -> Shading | None:
    """``shading`` where it changes the image, else None (the unlit variant, bit-identical to
    a ray caster without shading)."""
    if shading is not None and not isinstance(shading, Shading):
        raise SettingsError(f"shading must be a core.lighting.Shading or None, got {type(shading).__name__}")
    return shading if shading is not None and shading.active else None


def check_filter(filter: str) -> str:
    if filter not in FILTERS:
        raise SettingsError(f"filter must be one of {', '.join(FILTERS)}; got {filter!r}")
    return filter


def variant_defines(base: tuple[str, ...], shading: Shading | None, filter: str, iso: bool = False,
                    cuts: Cuts | None = None, channels: int = 1) -> tuple[str, ...]:
    """``base`` (raycast_defines) with the shading, filter, iso-surface and cut switches; iso
    replaces the compositing define; uncut frames (cuts None or Cuts()) compile no cut code;
    ``channels``: the volume's (several light their channels from plain texels)."""
    defines = [d for d in base if not (iso and d.startswith("COMPOSITING_"))]
    if iso:
        defines.append(COMPOSITING_ISO)
    if lit(shading) is not None:
        defines += [SHADING, *shading.defines()]
    if check_filter(filter) == "cubic":
        defines.append(FILTER_CUBIC)
    if texture_form(shading, filter, channels) == "lit":
        defines.append(GRADIENT_TEXELS)
    if cuts:
        defines += glsl_defines(cuts)
    return tuple(defines)


def texture_form(shading: Shading | None, filter: str, channels: int = 1) -> str:
    """What the volume texture of a frame holds (core.gpu.volume_texture.FORMS): lit trilinear
    frames of one channel read values and gradients in one fetch (core/gradient.py); a volume
    of ``channels`` > 1 holds its plain values, lit or not (its gradients by central differences)."""
    if check_filter(filter) == "cubic":
        return "cubic"
    return "lit" if lit(shading) is not None and channels == 1 else "scalar"
