"""Gradient lighting of emission (PAPER.md section 2): lights and shading parameters as data,
and the float64 maths that addon/shaders/shading.glsl mirrors line for line.

Everything is in box space (the volume fills [0, extent]); gradients are of the windowed scalar
s in [0, 1] per box unit, so anisotropic spacing is already in them. The normal is
n = -grad s / |grad s| (pointing to lower values: outward on a dense object), turned to face
the viewer, so a surface seen from behind is lit too (two-sided lighting, as volume renderers
do: the sign of a volume's gradient says nothing about which side a viewer is on).

Every model is affine in the emission L, shaded = L * scale + offset, with scale and offset
from the gradient, view and lights only. That is what lets pre-integration keep its table:
a segment's premultiplied colour C (the integral of L tau T) is shaded as
C * scale + alpha * offset, exact when scale and offset are constant over the segment
(core/reference.py explains where along the segment they are taken).

* Blinn-Phong: scale = ambient + diffuse sum_l c_l max(n.l, 0),
  offset = specular sum_l c_l max(n.h, 0)^shininess (only where n.l > 0), h = |l + v|.
* Gooch: t_l = (1 + n.l) / 2 blends a cool tone (facing away) into a warm one (facing the
  light), each with a share of the emission (Gooch et al. 1998: k = tone + mix L):
  scale = ambient + diffuse sum_l c_l mix(cool_mix, warm_mix, t_l),
  offset = diffuse sum_l c_l mix(cool, warm, t_l) + the Blinn-Phong specular.
* The fade: w = smoothstep(0, fade, |grad s| h) blends the shaded result into the unshaded one
  (h: the finest axis's voxel in box units, so ``fade`` is a change of s per voxel and means
  the same at every resolution: noise of a level or two stays unshaded at 128^3 and 1024^3),
  scale -> mix(1, scale, w), offset -> w offset, so homogeneous regions (no gradient, no normal)
  keep their plain emission: no NaN, no black speckle from a noise-driven normal.
* Gradient-magnitude opacity (off unless gradient_opacity > 0): tau -> tau mix(1, w, k), which
  hides homogeneous regions and keeps boundaries.

c_l is a light's colour times its strength; l the unit vector towards it: for a directional
light -direction, for a point light (position - p) / |position - p| (no distance falloff),
for the headlight -ray direction (a light at the eye, along each ray).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .errors import SettingsError
from .jsonfile import load_json

if TYPE_CHECKING:
    from .settings import RenderSettings

MODELS = ("none", "phong", "gooch")
LIGHT_KINDS = ("headlight", "directional", "point")
# the shader's fixed light array (addon/shaders/shading.glsl, MAX_LIGHTS)
MAX_LIGHTS = 4
# a fade weight this small changes no float32 pixel (2^-24 apart at 1), lights of a thousand
# times the default strength included
INVISIBLE_WEIGHT = 2.0 ** -40


@dataclass(frozen=True)
class Light:
    """One light. ``vector``: the direction the light travels (directional) or its position
    (point), in box space; unused by the headlight."""

    kind: str = "headlight"
    vector: tuple[float, float, float] = (0.0, 0.0, -1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    strength: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in LIGHT_KINDS:
            raise SettingsError(f"light type must be one of {', '.join(LIGHT_KINDS)}; got {self.kind!r}")
        vector, color = _triple(self.vector, "light vector"), _triple(self.color, "light color")
        if self.kind == "directional" and np.linalg.norm(vector) < 1e-12:
            raise SettingsError("light direction must not be zero")
        if min(color) < 0:
            raise SettingsError(f"light color must be three non-negative numbers, got {self.color}")
        if not (isinstance(self.strength, (int, float)) and np.isfinite(self.strength) and self.strength >= 0):
            raise SettingsError(f"light strength must be a non-negative number, got {self.strength!r}")
        object.__setattr__(self, "vector", vector)
        object.__setattr__(self, "color", color)
        object.__setattr__(self, "strength", float(self.strength))

    @property
    def radiance(self) -> np.ndarray:
        """c_l: colour times strength."""
        return np.array(self.color) * self.strength

    def towards(self, points: np.ndarray, ray_direction: np.ndarray) -> np.ndarray:
        """Unit vectors l from points (..., 3) towards the light."""
        if self.kind == "headlight":
            return -np.broadcast_to(ray_direction, points.shape)
        if self.kind == "directional":
            return np.broadcast_to(-_unit(np.array(self.vector)), points.shape)
        return _unit(np.array(self.vector) - points)

    @classmethod
    def from_dict(cls, d: object, name: str = "light") -> Light:
        if not isinstance(d, dict):
            raise SettingsError(f"{name}: each light must be a JSON object")
        kind = d.get("type", "headlight")
        if not isinstance(kind, str):
            raise SettingsError(f"{name}: a light's type must be a string, got {kind!r}")
        key = {"directional": "direction", "point": "position"}.get(kind)
        if key is not None and key not in d:
            raise SettingsError(f"{name}: a {kind} light needs {key!r}")
        try:
            return cls(kind, d[key] if key else (0.0, 0.0, -1.0), d.get("color", (1.0, 1.0, 1.0)),
                       d.get("strength", 1.0))
        except SettingsError as e:
            raise SettingsError(f"{name}: {e}") from None


@dataclass(frozen=True)
class Shading:
    """How emission is lit by the gradient (see the module docstring for the formulas).

    ``fade``: the change of s per voxel (of the finest axis) above which shading applies in
    full, 0.02 = 5 levels of 8-bit data; below it the shading fades into the plain emission. ``gradient_opacity`` in [0, 1]: how
    much low gradients also lower the extinction (0: off).
    """

    model: str = "none"
    ambient: float = 0.2
    diffuse: float = 0.8
    specular: float = 0.3
    shininess: float = 32.0
    cool: tuple[float, float, float] = (0.0, 0.0, 0.4)
    warm: tuple[float, float, float] = (0.4, 0.4, 0.0)
    cool_mix: float = 0.2
    warm_mix: float = 0.6
    fade: float = 0.02
    gradient_opacity: float = 0.0
    lights: tuple[Light, ...] = field(default_factory=lambda: (Light(),))

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise SettingsError(f"shading must be one of {', '.join(MODELS)}; got {self.model!r}")
        for name in ("ambient", "diffuse", "specular", "cool_mix", "warm_mix"):
            _check_number(getattr(self, name), name, 0.0)
        _check_number(self.shininess, "shininess", 1.0)
        if not (isinstance(self.fade, (int, float)) and np.isfinite(self.fade) and self.fade > 0):
            raise SettingsError(f"shading fade must be a positive change of s per voxel, got {self.fade!r}")
        if not (isinstance(self.gradient_opacity, (int, float)) and 0.0 <= self.gradient_opacity <= 1.0):
            raise SettingsError(f"gradient_opacity must lie in [0, 1], got {self.gradient_opacity!r}")
        object.__setattr__(self, "cool", _triple(self.cool, "cool"))
        object.__setattr__(self, "warm", _triple(self.warm, "warm"))
        lights = tuple(self.lights)
        if not all(isinstance(light, Light) for light in lights):
            raise SettingsError("lights must be Light objects")
        if len(lights) > MAX_LIGHTS:
            raise SettingsError(f"at most {MAX_LIGHTS} lights, got {len(lights)}")
        object.__setattr__(self, "lights", lights)

    @property
    def active(self) -> bool:
        """Whether the image differs from unshaded emission-absorption at all."""
        return self.model != "none" or self.gradient_opacity > 0

    def fade_weight(self, magnitude: np.ndarray, voxel: float) -> np.ndarray:
        """w = smoothstep(0, fade, |grad s| voxel) for |grad s| per box unit, voxel in box units."""
        x = np.clip(np.asarray(magnitude, dtype=np.float64) * voxel / self.fade, 0.0, 1.0)
        return x * x * (3.0 - 2.0 * x)

    def affine(self, gradient: np.ndarray, ray_direction: np.ndarray, points: np.ndarray,
               voxel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scale (..., 3), offset (..., 3), extinction factor (...)) at points (..., 3) with
        gradients (..., 3) of s per box unit, seen along unit ray directions (..., 3), for a
        volume whose finest voxel is ``voxel`` box units:
        shaded emission = L * scale + offset, shaded tau = tau * factor. Finite everywhere."""
        gradient = np.asarray(gradient, dtype=np.float64)
        points = np.asarray(points, dtype=np.float64)
        ray_direction = np.broadcast_to(np.asarray(ray_direction, dtype=np.float64), points.shape)
        magnitude = np.linalg.norm(gradient, axis=-1)
        w = self.fade_weight(magnitude, voxel)
        factor = 1.0 - self.gradient_opacity * (1.0 - w)
        scale = np.ones(points.shape)
        offset = np.zeros(points.shape)
        if self.model == "none":
            return scale, offset, factor
        normal = -gradient / np.maximum(magnitude, 1e-30)[..., None]
        view = -ray_direction
        normal = np.where((_dot(normal, view) < 0.0)[..., None], -normal, normal)
        scale = np.full(points.shape, self.ambient)
        for light in self.lights:
            towards = light.towards(points, ray_direction)
            c = light.radiance
            n_l = _dot(normal, towards)
            if self.model == "phong":
                scale = scale + self.diffuse * np.maximum(n_l, 0.0)[..., None] * c
            else:
                t = ((1.0 + n_l) / 2.0)[..., None]
                scale = scale + self.diffuse * c * (self.cool_mix + (self.warm_mix - self.cool_mix) * t)
                offset = offset + self.diffuse * c * (np.array(self.cool)
                                                      + (np.array(self.warm) - np.array(self.cool)) * t)
            half = _unit(towards + view)
            glint = np.where(n_l > 0.0, np.maximum(_dot(normal, half), 0.0) ** self.shininess, 0.0)
            offset = offset + self.specular * glint[..., None] * c
        w3 = w[..., None]
        return 1.0 + w3 * (scale - 1.0), w3 * offset, factor

    def defines(self) -> tuple[str, ...]:
        """The #defines that compile this shading into addon/shaders/shading.glsl: the model, the
        number of lights, which of them are point lights (a bit each) and whether gradient
        opacity applies. Positions, directions and colours stay uniforms: moving a light
        compiles nothing."""
        point_lights = sum(1 << i for i, light in enumerate(self.lights) if light.kind == "point")
        model = () if self.model == "none" else (f"SHADE_{self.model.upper()}",)
        return (*model, f"LIGHT_COUNT {len(self.lights)}", f"POINT_LIGHTS {point_lights}",
                *(("GRADIENT_OPACITY",) if self.gradient_opacity > 0 else ()))

    def shows(self, largest_change: float) -> bool:
        """Whether the lighting can change a pixel where |grad s| h never exceeds
        ``largest_change`` (h the finest voxel): the fade keeps it below INVISIBLE_WEIGHT."""
        return float(self.fade_weight(np.float64(largest_change), 1.0)) >= INVISIBLE_WEIGHT

    def uniforms(self, voxel: float, name: str = "u_lighting",
                 largest_change: float = math.inf) -> dict[str, object]:
        """Values of the GLSL ``Lighting`` struct (addon/shaders/shading.glsl) for a uniform
        called ``name`` and a volume whose finest voxel is ``voxel`` box units: {uniform name:
        value} as moderngl names them (arrays as lists). The shader's fade is per box unit.

        largest_change: a bound of |grad s| h over the volume (core.gradient.largest_change).
        Where the lighting cannot show (a value window far wider than the data), the shader
        gets a light model that leaves the emission as it is, whatever the normal: its float32
        gradients are then so small that their squares vanish and the normal is no unit
        vector, which would make inf and NaN of the model's products. Gradient opacity stays."""
        lights = list(self.lights) + [Light(strength=0.0)] * (MAX_LIGHTS - len(self.lights))
        kinds = {"headlight": -1.0, "directional": 0.0, "point": 1.0}
        model = self if self.shows(largest_change) else _UNLIT_MODEL
        out: dict[str, object] = {
            f"{name}.ambient": model.ambient,
            f"{name}.diffuse": model.diffuse, f"{name}.specular": model.specular,
            f"{name}.shininess": model.shininess, f"{name}.cool": model.cool, f"{name}.warm": model.warm,
            f"{name}.cool_mix": model.cool_mix, f"{name}.warm_mix": model.warm_mix,
            f"{name}.fade": self.fade / voxel, f"{name}.gradient_opacity": self.gradient_opacity,
            f"{name}.light": [(*light.vector, kinds[light.kind]) for light in lights],
            f"{name}.radiance": [tuple(light.radiance) for light in lights]}
        return out


def shading_of(settings: RenderSettings, lights: Sequence[Light] | None = None) -> Shading | None:
    """The Shading ``settings`` ask for (its shading model and gradient_opacity), lit by
    ``lights`` (None or none: the headlight); None where the frame is unlit: shading "none"
    without gradient opacity, or a compositing that is never lit (its mode's ``lit``: mip
    shows the maximum only). core.request.make_request derives a frame's shading with it, once."""
    shading = Shading(model=settings.shading, gradient_opacity=settings.gradient_opacity,
                      lights=tuple(lights) if lights else (Light(),))
    return shading if shading.active and settings.compositing_mode.lit else None


def lights_from_dict(d: object, name: str = "lights") -> tuple[Light, ...]:
    """Lights from ``{"lights": [{"type": "directional", "direction": [x, y, z], "color": [r, g, b],
    "strength": 1}, {"type": "point", "position": [...]}, {"type": "headlight"}]}`` or the bare list."""
    items = d.get("lights") if isinstance(d, dict) else d
    if not isinstance(items, list) or not items:
        raise SettingsError(f"{name}: expected {{\"lights\": [{{\"type\": ...}}, ...]}} with at least one light")
    if len(items) > MAX_LIGHTS:
        raise SettingsError(f"{name}: at most {MAX_LIGHTS} lights, got {len(items)}")
    return tuple(Light.from_dict(item, f"{name}: light {i}") for i, item in enumerate(items))


def load_lights(path: str | os.PathLike) -> tuple[Light, ...]:
    """The lights of a JSON file (``--light FILE.json``); see :func:`lights_from_dict`."""
    return lights_from_dict(load_json(path, "lights"), name=str(path))


def _triple(value: object, name: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(c) for c in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise SettingsError(f"{name} must be three numbers, got {value!r}") from None
    if len(v) != 3 or not all(np.isfinite(v)):
        raise SettingsError(f"{name} must be three finite numbers, got {value!r}")
    return v  # type: ignore[return-value]


def _check_number(value: object, name: str, lowest: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value >= lowest):
        raise SettingsError(f"shading {name} must be a number >= {lowest:g}, got {value!r}")


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...c,...c->...", a, b)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


# the light model whose shaded emission is the emission (scale 1, offset 0) for any normal
_UNLIT_MODEL = Shading(ambient=1.0, diffuse=0.0, specular=0.0, shininess=1.0, cool=(0.0, 0.0, 0.0),
                       warm=(0.0, 0.0, 0.0), cool_mix=0.0, warm_mix=0.0)
