"""How the channels of a multi-channel volume are styled and combined along a ray.

Each channel has its own transfer function, value window, visibility, weight and blend
(:class:`ChannelStyle`). The blends:

- ``media`` (the default): the channels are media sharing space. At a sample their extinctions
  add, tau = sum_c w_c tau_c(s_c), and the emission is the extinction-weighted mean of their
  colours, L = sum_c w_c tau_c L_c / tau: the weight scales a channel's extinction (and so its
  emission with it).
- ``additive``: the channel emits w_c tau_c L_c per unit length and absorbs nothing; its light is
  attenuated by the media in front of it (fluorescence channels composed additively).
- ``mip``: the channel's own maximum intensity projection, its TF's premultiplied colour at the
  ray's largest s_c times w_c, added over the rest of the ray's colour.

Pre-integration per channel (:func:`combine_segments`): each channel's table gives, for a segment
over which s_c runs linearly, its premultiplied colour C_c and opacity a_c with the channel
alone. Since extinctions add, the segment's transmittance is the product of the channels', so
its optical depth is D = sum_c w_c D_c with D_c = -ln(1 - a_c), and its opacity is
1 - exp(-D) = 1 - prod_c (1 - a_c)^w_c: exact. Its colour is not separable in general (each
channel's light is absorbed by the others inside the segment); it is taken as the channels'
emitted light E_c = C_c D_c / a_c (what C_c is before the channel's own absorption) weighted by
their share of the optical depth: C = (alpha / D) sum_c w_c E_c, exact where the channels' share
of the extinction and their colours stay constant within the segment, and within the
discretisation error elsewhere (tests/test_channels.py measures it against the float64
reference's exact integral). An additive channel adds its E_c times w_c unattenuated inside its
own segment. The ray caster (addon/shaders/raycast.glsl, CHANNELS) does the same in float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SettingsError
from .histogram import first_look
from .transfer import MAX_ALPHA, ControlPoint, TransferFunction
from .volume import Volume

BLENDS = ("media", "additive", "mip")
MAX_WEIGHT = 100.0
# below this opacity a segment's colour has no absorption to undo: it is its own emission
MIN_SEGMENT_ALPHA = 1e-7
# the first look's colour of channel i of a file that gives none (cycled)
CHANNEL_COLOURS = ((1.0, 0.25, 0.2), (0.3, 1.0, 0.3), (0.3, 0.5, 1.0), (1.0, 0.85, 0.2),
                   (1.0, 0.3, 1.0), (0.2, 1.0, 1.0), (1.0, 0.6, 0.2), (0.8, 0.8, 0.8))


@dataclass(frozen=True)
class ChannelStyle:
    """How one channel renders: ``tf``, ``window`` (data units; None: the channel's own),
    ``visible``, ``weight`` (0..MAX_WEIGHT: scales its extinction, or its emission where
    additive, or its projection where mip) and ``blend`` (BLENDS)."""

    tf: TransferFunction
    window: tuple[float, float] | None = None
    visible: bool = True
    weight: float = 1.0
    blend: str = "media"

    def checked(self, name: str) -> ChannelStyle:
        """This style validated (SettingsError naming channel ``name``), the weight a float."""
        if not isinstance(self.tf, TransferFunction):
            raise SettingsError(f"{name}: transfer function must be a core.transfer.TransferFunction, "
                                f"got {type(self.tf).__name__}")
        if self.blend not in BLENDS:
            raise SettingsError(f"{name}: blend must be one of {', '.join(BLENDS)}, got {self.blend!r}")
        try:
            weight = float(self.weight)
        except (TypeError, ValueError):
            weight = float("nan")
        if not 0.0 <= weight <= MAX_WEIGHT:
            raise SettingsError(f"{name}: weight must be a number in [0, {MAX_WEIGHT:g}], got {self.weight!r}")
        return ChannelStyle(self.tf, self.window, bool(self.visible), weight, self.blend)

    @property
    def shown(self) -> bool:
        """Whether the channel adds anything to a frame."""
        return self.visible and self.weight > 0.0


def blend_weights(styles, blend: str) -> np.ndarray:
    """Per channel: its weight where it is shown with ``blend``, else 0."""
    return np.array([s.weight if s.shown and s.blend == blend else 0.0 for s in styles])


def emitted_segments(segments: np.ndarray) -> np.ndarray:
    """Pre-integrated segments (..., 4: premultiplied colour C, opacity a) as (..., 4: emitted
    light E = C D / a, optical depth D = -ln(1 - a)): the form the channels combine in, linear
    in the segment's length (the ray caster's channel tables hold it)."""
    alpha = np.minimum(segments[..., 3], MAX_ALPHA)
    depth = -np.log1p(-alpha)
    faint = alpha <= MIN_SEGMENT_ALPHA
    emitted = segments[..., :3] * np.where(faint, 1.0, depth / np.where(faint, 1.0, alpha))[..., None]
    return np.concatenate([emitted, depth[..., None]], axis=-1)


def combine_segments(segments: np.ndarray, media: np.ndarray, additive: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA (..., 4) of segments whose channels' own pre-integrated segments are
    ``segments`` (..., C, 4), by the module's model; media, additive: (C,) weights."""
    light = emitted_segments(segments)
    emitted, depth = light[..., :3], light[..., 3]
    total = np.einsum("...c,c->...", depth, media)
    opacity = -np.expm1(-total)
    media_light = np.einsum("...ck,c->...k", emitted, media)
    ratio = np.where(total > MIN_SEGMENT_ALPHA, opacity / np.where(total > MIN_SEGMENT_ALPHA, total, 1.0), 1.0)
    colour = media_light * ratio[..., None] + np.einsum("...ck,c->...k", emitted, additive)
    return np.concatenate([colour, opacity[..., None]], axis=-1)


def add_projections(image: np.ndarray, projections: np.ndarray) -> np.ndarray:
    """``image`` (..., 4) with the mip channels' premultiplied projections (..., C, 4) (weighted
    already) added: colours add, opacity 1 - (1 - a) prod (1 - a_c)."""
    alpha = np.clip(projections[..., 3], 0.0, 1.0)
    rgb = image[..., :3] + projections[..., :3].sum(axis=-2)
    opacity = 1.0 - (1.0 - image[..., 3]) * np.prod(1.0 - alpha, axis=-1)
    return np.concatenate([rgb, opacity[..., None]], axis=-1)


def first_look_styles(volume: Volume) -> tuple[ChannelStyle, ...]:
    """Each channel's first look (core.histogram.first_look of the channel alone: its window
    and ramp), the ramp in the channel's colour (the file's, else CHANNEL_COLOURS'), as media."""
    styles = []
    for index, channel in enumerate(volume.channels):
        look = first_look(volume.channel_volume(index))
        colour = channel.color or CHANNEL_COLOURS[index % len(CHANNEL_COLOURS)]
        tf = look.transfer_function.replace(points=[ControlPoint(p.s, colour, p.alpha)
                                                    for p in look.transfer_function.points],
                                            name=f"first look of {channel.name}")
        styles.append(ChannelStyle(tf, look.window))
    return tuple(styles)

