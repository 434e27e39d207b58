"""A float64 NumPy renderer of the same model: slow, exact, the yardstick of every GPU mode.

Trilinear reconstruction identical to GL_LINEAR on texel centres with clamp to edge (or the
prefiltered tricubic B-spline of core/tricubic.py, ``filter="cubic"``), the continuous (not
tabulated) transfer function, and midpoint steps with exact per-step attenuation, refined by
doubling until the image stops changing.

Shading (core/lighting.py) lights each sample's emission by the gradient of the reconstructed
field: for trilinear the voxels' central differences (one voxel per axis) interpolated, which
is the central difference of the field itself (core/gradient.py), zero where the window clamps
s; for tricubic the spline's own derivative.

:func:`render_segments` is the shader's fixed-step discretisation in float64 (one ray through
each pixel centre, segment boundaries b_0 = t0, b_j = t0 + j d, b_n = t1), so that shaded
post-classification and pre-integration can be measured against the converged integral before
any GPU runs them. Shaded pre-integration takes the segment's pre-integrated colour C and
opacity alpha (exact for s linear between s_f and s_b) and shades them affinely:
C * scale + alpha * offset (optical depth times the opacity factor), with the shading of the
two ends averaged (``preint_at="ends"``, trilinear: the shader fetches each end's gradient with
its value, so lighting costs no fetch) or taken at the midpoint (``"mid"``, tricubic: the
spline's gradient is computed there). Against the converged shaded integral (Blinn-Phong, a
headlight, the scenes of tests/scenes.py at 32 and 64 samples) the ends are within 25 % of the
midpoint's error and below post's (tests/test_reference_shading.py asserts both; the gap is
where the gradient turns within a step, none on a sharp shell); the midpoint would cost a fetch
per visible segment, more than the lighting itself on llvmpipe. Pre-integration keeps its
advantage shaded: at most half post's error on the sharp shell (the same tests).

:func:`render_isosurface`: the first point where s reaches an iso value along each ray, found
between two samples and refined by bisection, shaded with the gradient there.

Channels (core/channels.py): :func:`render_reference` and :func:`render_segments` take the
styles of a multi-channel volume (``channels``, as core.request.channel_styles makes them) and
integrate the channels' mixture sample by sample: extinctions add, the media's emission is the
extinction-weighted sum of their colours, additive channels emit without absorbing, mip
channels add their projections; the exact integral in render_reference, the shader's
per-channel pre-integration combined (core.channels.combine_segments) in render_segments.
Multi-channel frames are trilinear; with ``shading`` each media or additive channel's emission
and extinction are lit by the gradient of its own field before they mix (a segment of
render_segments as one channel's: post by its front's shading, pre-integration by the mean of
its ends'; the cut faces' lighting is not modelled for them), mip channels stay unlit; cuts keep their intervals as for one channel, a
"tf" cap shows the mixture's colour at the face (the media and additive channels' colours
weighted by their extinctions there, where it is above zero), a "grey" one the largest s of the
shown channels, and the mip channels' peaks are taken over what the rays keep in front of the
first opaque cap (the shader's march stops there).

Several placed volumes (core/scene.py): :func:`render_scene_reference` integrates a frame of
them, each ray split exactly where each volume enters and leaves (its box and cuts), the present
volumes' channels mixed per sample as a volume's channels are, each volume's extinction in its
own box units.

Cuts (core/cuts.py): every renderer takes ``cuts`` and integrates each kept interval of a ray
(Cuts.kept) exactly from its start, composited in ray order (the maximum over them for mip, the
first hit for the iso-surface), as the ray caster does. Where an interval starts on a cut face,
a cap shows there, opaque (cap "tf": the transfer function's colour at the face's value, where
its extinction is above zero; "grey": the value s as grey), and with ``cut_shading`` the first
CUT_SHADING_VOXELS of the interval are lit by the face's normal instead of the data's gradient
(a capped face is lit by it too; unlit where cut shading is off).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .camera import Camera
from .channels import ChannelStyle, add_projections, blend_weights, combine_segments
from .cuts import CAPS, CUT_SHADING_VOXELS, FACE_GRADIENT, NO_FACE, Cuts, KeptIntervals
from .errors import SettingsError
from .gradient import central_differences
from .isosurface import ISO_BISECTIONS, ISO_STEP_VOXELS
from .lighting import Shading
from .preintegration import meets_sharp, sharp_cells, sharp_prefix
from .scene import SceneRequest
from .settings import SETTINGS, mode_of, table_size_for
from .transfer import MAX_ALPHA, TransferFunction
from .tricubic import FILTERS, bspline_coefficients, tricubic
from .volume import Volume

PREINT_SUBSTEPS = 64  # midpoint sub-steps of one pre-integrated segment (s linear inside it)
# where render_segments takes a pre-integrated segment's gradient: the mean of its ends' or at its midpoint
PREINT_AT = ("ends", "mid")
# render_segments models the ray caster's default: adaptive pre-integration as the setting's default
ADAPTIVE_DEFAULT: bool = SETTINGS["adaptive_preint"].default


def box_intersection(origin: np.ndarray, direction: np.ndarray, extent: np.ndarray):
    """Entry and exit distances of rays against [0, extent] (t0 >= 0: rays start at origin)."""
    safe = np.where(np.abs(direction) < 1e-20, 1e-20, direction)
    ta, tb = -origin / safe, (extent - origin) / safe
    t0 = np.maximum(np.minimum(ta, tb).max(axis=-1), 0.0)
    t1 = np.maximum(ta, tb).min(axis=-1)
    return t0, t1


class TrilinearField:
    """s(p) for box-space points p, exactly as GL_LINEAR + clamp to edge + the window map."""

    def __init__(self, volume: Volume) -> None:
        self.values = np.asarray(volume.data, dtype=np.float64)
        self.shape = np.array(volume.dims)  # (nx, ny, nz)
        self.extent = volume.extent
        self.window = volume.stored_window
        self.flat = self.values.ravel()

    def _interpolate(self, flat: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Trilinear interpolation of per-voxel values ``flat`` (x fastest) at points p."""
        x = np.clip(p / self.extent * self.shape - 0.5, 0.0, self.shape - 1)
        i0 = np.minimum(np.floor(x).astype(np.int64), self.shape - 1)
        f = x - i0
        i1 = np.minimum(i0 + 1, self.shape - 1)
        nx, ny = self.shape[0], self.shape[1]
        out = 0.0
        for cx, wx in ((i0[..., 0], 1 - f[..., 0]), (i1[..., 0], f[..., 0])):
            for cy, wy in ((i0[..., 1], 1 - f[..., 1]), (i1[..., 1], f[..., 1])):
                for cz, wz in ((i0[..., 2], 1 - f[..., 2]), (i1[..., 2], f[..., 2])):
                    out = out + wx * wy * wz * flat[cx + nx * (cy + ny * cz)]
        return out

    def __call__(self, p: np.ndarray) -> np.ndarray:
        lo, hi = self.window
        return np.clip((self._interpolate(self.flat, p) - lo) / (hi - lo), 0.0, 1.0)

    @property
    def voxel(self) -> np.ndarray:
        """One voxel per axis in box units: the central-difference step."""
        return self.extent / self.shape

    @cached_property
    def _differences(self) -> list[np.ndarray]:
        """Per axis (x, y, z): the voxels' central differences, stored units per box unit."""
        return [central_differences(self.values, axis, dtype=np.float64).ravel() / self.voxel[k]
                for k, axis in enumerate((2, 1, 0))]

    @property
    def finest_voxel(self) -> float:
        """The shading fade's unit (core/lighting.py)."""
        return float(self.voxel.min())

    def gradient(self, p: np.ndarray) -> np.ndarray:
        """grad s (..., 3) per box unit: the voxels' central differences (one voxel per axis)
        interpolated, which is the central difference of the field (core/gradient.py); zero
        where the window clamps s."""
        lo, hi = self.window
        value = self._interpolate(self.flat, p)
        inside = ((value > lo) & (value < hi))[..., None]
        out = np.stack([self._interpolate(d, p) for d in self._differences], axis=-1) / (hi - lo)
        return np.where(inside, out, 0.0)


class TricubicField:
    """s(p) from the prefiltered tricubic B-spline (core/tricubic.py), clamp to edge, window."""

    def __init__(self, volume: Volume) -> None:
        self.coefficients = bspline_coefficients(volume.data, volume.name)
        self.shape = np.array(volume.dims)
        self.extent = volume.extent
        self.window = volume.stored_window

    @property
    def finest_voxel(self) -> float:
        return float((self.extent / self.shape).min())

    def _index(self, p: np.ndarray) -> np.ndarray:
        return p / self.extent * self.shape - 0.5

    def __call__(self, p: np.ndarray) -> np.ndarray:
        lo, hi = self.window
        return np.clip((tricubic(self.coefficients, self._index(p)) - lo) / (hi - lo), 0.0, 1.0)

    def gradient(self, p: np.ndarray) -> np.ndarray:
        """The spline's own gradient per box unit (zero where the window clamps s)."""
        lo, hi = self.window
        value, grad = tricubic(self.coefficients, self._index(p), gradient=True)
        inside = ((value > lo) & (value < hi))[..., None]
        return np.where(inside, grad * (self.shape / self.extent) / (hi - lo), 0.0)


def make_field(volume: Volume, filter: str = "linear") -> TrilinearField | TricubicField:
    if filter not in FILTERS:
        raise SettingsError(f"filter must be one of {', '.join(FILTERS)}; got {filter!r}")
    return TrilinearField(volume) if filter == "linear" else TricubicField(volume)


@dataclass(frozen=True)
class FaceLight:
    """The cut face lighting of one interval per ray: samples at t < until (n,) are lit by the
    face's normal (n, 3), not the data's gradient (until -inf: not lit by a face)."""

    normal: np.ndarray
    until: np.ndarray


def _gradient(field, points, t, face: FaceLight | None):
    """grad s at points (n, k, 3) at distances t (n, k), a cut face's where ``face`` lights them."""
    gradient = field.gradient(points)
    if face is None:
        return gradient
    lit = (t < face.until[:, None])[..., None]
    return np.where(lit, -face.normal[:, None, :] * FACE_GRADIENT, gradient)


def _shaded_samples(field, tf, unit, points, direction, shading, t=None, face: FaceLight | None = None):
    """L (shaded, (..., 3)) and tau (..., ) at points (at distances t) seen along direction."""
    e = tf.emission_extinction(field(points), unit)
    if shading is None or not shading.active:
        return e[..., :3], e[..., 3]
    gradient = field.gradient(points) if face is None else _gradient(field, points, t, face)
    scale, offset, factor = shading.affine(gradient, direction, points, field.finest_voxel)
    return e[..., :3] * scale + offset, e[..., 3] * factor


def _integrate(field, tf, unit, origin, direction, t0, t1, steps, compositing, shading=None, block=64,
               face: FaceLight | None = None):
    n = origin.shape[0]
    length = np.maximum(t1 - t0, 0.0)
    h = length / steps
    colour = np.zeros((n, 3))
    transmittance = np.ones(n)
    peak = field(origin + direction * t0[:, None]) if compositing == "mip" else None
    for start in range(0, steps, block):
        k = np.arange(start, min(start + block, steps)) + 0.5
        t = t0[:, None] + h[:, None] * k[None, :]
        points = origin[:, None, :] + direction[:, None, :] * t[..., None]
        if compositing == "mip":
            peak = np.maximum(peak, field(points).max(axis=1))
            continue
        if shading is None:
            e = tf.emission_extinction(field(points), unit)
            emission, tau = e[..., :3], e[..., 3]
        else:
            emission, tau = _shaded_samples(field, tf, unit, points, direction[:, None, :], shading, t, face)
        a = -np.expm1(-tau * h[:, None])
        before = np.cumprod(np.concatenate([np.ones((n, 1)), 1.0 - a[:, :-1]], axis=1), axis=1)
        w = transmittance[:, None] * before * a
        colour += np.einsum("nk,nkc->nc", w, emission)
        transmittance = transmittance * before[:, -1] * (1.0 - a[:, -1])
    if compositing == "mip":
        # the peak of s (n,), -inf where the ray keeps nothing
        return np.where(length > 0, np.maximum(peak, field(origin + direction * t1[:, None])), -np.inf)
    return np.concatenate([colour, (1.0 - transmittance)[:, None]], axis=1)


def _mip_colour(tf: TransferFunction, peak: np.ndarray) -> np.ndarray:
    """The TF's premultiplied colour at each ray's peak of s, transparent where it has none."""
    rgba = tf.rgba(np.where(np.isfinite(peak), peak, 0.0))
    out = np.concatenate([rgba[:, :3] * rgba[:, 3:], rgba[:, 3:]], axis=1)
    return np.where(np.isfinite(peak)[:, None], out, 0.0)


def _kept(cuts: Cuts | None, origin, direction, t0, t1) -> KeptIntervals:
    """The kept intervals of the rays (Cuts.kept); without cuts the one interval [t0, t1]."""
    if cuts is not None and not isinstance(cuts, Cuts):
        raise SettingsError(f"cuts must be a core.cuts.Cuts or None, got {type(cuts).__name__}")
    return (cuts or Cuts()).kept(origin, direction, t0, t1)


def _face_light(field, kept: KeptIntervals, i: int, shading, cut_shading: bool) -> FaceLight | None:
    """How interval i's cut face lights what lies behind it (None: unlit, or no cut shading)."""
    if shading is None or not cut_shading:
        return None
    on_face = kept.face_caps[:, i] != NO_FACE
    until = np.where(on_face, kept.spans[:, i, 0] + CUT_SHADING_VOXELS * field.finest_voxel, -np.inf)
    return FaceLight(kept.face_normals[:, i], until)


def _caps(field, tf, kept: KeptIntervals, i: int, origin, direction, shading, cut_shading: bool) -> np.ndarray:
    """Premultiplied RGBA (n, 4) of interval i's cap where it starts on a capped face: opaque
    (cap "tf" only where the TF's extinction at the face's value is above zero), else 0."""
    caps = kept.face_caps[:, i]
    points = origin + direction * kept.spans[:, i, :1]
    value = field(points)
    rgba = tf.rgba(value)
    grey = caps == CAPS.index("grey")
    shown = grey | ((caps == CAPS.index("tf")) & (rgba[:, 3] > 0.0))
    rgb = np.where(grey[:, None], value[:, None], rgba[:, :3])
    if shading is not None and cut_shading:
        scale, offset, _ = shading.affine(-kept.face_normals[:, i] * FACE_GRADIENT, direction, points,
                                          field.finest_voxel)
        rgb = rgb * scale + offset
    return np.where(shown[:, None], np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1), 0.0)


def _interval_rays(kept: KeptIntervals, i: int, origin, direction):
    """The rays whose interval i keeps something: (mask, their kept intervals, origins,
    directions, starts, ends)."""
    mask = ~kept.empty[:, i]
    sub = KeptIntervals(kept.spans[mask], kept.face_normals[mask], kept.face_caps[mask])
    return mask, sub, origin[mask], direction[mask], sub.spans[:, i, 0], sub.spans[:, i, 1]


def _integrate_kept(field, tf, unit, origin, direction, kept: KeptIntervals, steps, compositing, shading,
                    cut_shading: bool) -> np.ndarray:
    """The kept intervals each integrated with ``steps`` midpoint steps, composited in ray
    order behind their caps (the maximum of s over them for mip)."""
    n = origin.shape[0]
    peak = np.full(n, -np.inf)
    acc = np.zeros((n, 4))
    for i in range(kept.spans.shape[1]):
        mask, sub, o, r, start, end = _interval_rays(kept, i, origin, direction)
        if not mask.any():
            continue
        if compositing == "mip":
            peak[mask] = np.maximum(peak[mask], _integrate(field, tf, unit, o, r, start, end, steps, "mip"))
            continue
        front = acc[mask]
        front = front + (1.0 - front[:, 3:]) * _caps(field, tf, sub, i, o, r, shading, cut_shading)
        face = _face_light(field, sub, i, shading, cut_shading)
        acc[mask] = front + (1.0 - front[:, 3:]) * _integrate(field, tf, unit, o, r, start, end, steps,
                                                              compositing, shading, face=face)
    return _mip_colour(tf, peak) if compositing == "mip" else acc


def _rays(extent: np.ndarray, camera: Camera, size: tuple[int, int]):
    width, height = size
    origin, direction = camera.pixel_rays(width, height)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    t0, t1 = box_intersection(origin, direction, extent)
    return origin, direction, t0, t1, t1 > t0


def render_reference(volume: Volume, tf: TransferFunction, camera: Camera, size: tuple[int, int],
                     compositing: str = "ftb", tolerance: float = 2e-4, min_steps: int = 256,
                     max_steps: int = 16384, shading: Shading | None = None,
                     filter: str = "linear", cuts: Cuts | None = None, cut_shading: bool = True,
                     channels: tuple[ChannelStyle, ...] | None = None) -> np.ndarray:
    """Premultiplied RGBA (H, W, 4) float64 through pixel centres, row 0 at the top.

    Front-to-back and back-to-front are the same integral here; 'mip' takes the maximum.
    Steps per ray (per kept interval) double from ``min_steps`` until no channel moves by more
    than ``tolerance``. ``shading`` lights the emission by the gradient (not with 'mip', which
    shows the TF at the maximum); ``filter`` 'linear' (trilinear) or 'cubic' (prefiltered
    tricubic B-spline); ``cuts`` and ``cut_shading`` as the module docstring says. ``channels``:
    the styles of a multi-channel volume (``tf`` is then not read; trilinear, each channel lit by its own gradient).
    """
    if channels is not None:
        mixture = Mixture(volume, channels, filter, shading)

        def integrate(origin, direction, t0, t1, steps):
            return mixture.integrate_kept(origin, direction, _kept(cuts, origin, direction, t0, t1), steps, compositing)
        return _converged(volume.extent, camera, size, integrate, tolerance, min_steps, max_steps)
    if shading is not None and shading.active and not mode_of("compositing", compositing).lit:
        raise SettingsError(f"shading does not apply to {compositing} compositing (it shows the maximum only)")
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume.extent, camera, size)
    field = make_field(volume, filter)
    unit = tf.resolve_unit(volume.default_unit)
    out = np.zeros((width * height, 4))
    if hit.any():
        shade = shading if shading is not None and shading.active else None
        kept = _kept(cuts, origin[hit], direction[hit], t0[hit], t1[hit])
        args = (field, tf, unit, origin[hit], direction[hit], kept)
        steps = min_steps
        image = _integrate_kept(*args, steps, compositing, shade, cut_shading)
        while steps < max_steps:
            steps *= 2
            finer = _integrate_kept(*args, steps, compositing, shade, cut_shading)
            change = np.abs(finer - image).max()
            image = finer
            if change < tolerance:
                break
        else:
            warnings.warn(f"reference not converged at {steps} steps per ray (change {change:.2e})",
                          stacklevel=2)
        out[hit] = image
    return out.reshape(height, width, 4)


def _converged(extent: np.ndarray, camera: Camera, size: tuple[int, int], integrate, tolerance: float,
               min_steps: int, max_steps: int) -> np.ndarray:
    """The image of ``integrate(origin, direction, t0, t1, steps=)`` (RGBA per ray) with the
    steps doubled from min_steps until no value moves by more than ``tolerance``."""
    width, height = size
    origin, direction, t0, t1, hit = _rays(extent, camera, size)
    out = np.zeros((width * height, 4))
    if hit.any():
        rays = (origin[hit], direction[hit], t0[hit], t1[hit])
        steps = min_steps
        image = integrate(*rays, steps=steps)
        while steps < max_steps:
            steps *= 2
            finer = integrate(*rays, steps=steps)
            change = np.abs(finer - image).max()
            image = finer
            if change < tolerance:
                break
        else:
            warnings.warn(f"reference not converged at {steps} steps per ray (change {change:.2e})", stacklevel=3)
        out[hit] = image
    return out.reshape(height, width, 4)


class Mixture:
    """The channels of a multi-channel volume styled by ``channels``, sampled in float64."""

    def __init__(self, volume: Volume, channels: tuple[ChannelStyle, ...], filter: str = "linear",
                 shading: Shading | None = None) -> None:
        if filter != "linear":
            raise SettingsError("a volume of several channels renders trilinear")
        self.shading = shading if shading is not None and shading.active else None
        if len(channels) != volume.channel_count:
            raise SettingsError(f"{volume.name} has {volume.channel_count} channel(s), got styles for {len(channels)}")
        self.styles = channels
        self.fields = [TrilinearField(volume.channel_volume(i).with_windows([style.window]))
                       for i, style in enumerate(channels)]
        self.units = [style.tf.resolve_unit(volume.default_unit) for style in channels]
        self.media, self.additive, self.mip = (blend_weights(channels, blend) for blend in ("media", "additive", "mip"))
        self.shown = [i for i, style in enumerate(channels) if style.shown]

    def values(self, points: np.ndarray) -> np.ndarray:
        """s per channel at points: (..., C)."""
        return np.stack([f(points) for f in self.fields], axis=-1)

    def shades(self, points: np.ndarray, direction: np.ndarray, to_box: np.ndarray | None = None,
               voxel: float | None = None) -> list | None:
        """Per channel the lighting (scale, offset, factor) at points (..., 3) seen along unit
        directions (..., 3), by the gradient of the channel's own field (None for channels that
        emit nothing; None in all where the mixture is unlit). ``to_box``: the linear part of
        the map from the points' space into the volume's box (its gradients move by its
        transpose) and ``voxel`` the finest voxel in that space (default: the box itself)."""
        if self.shading is None:
            return None
        out = []
        for c, field in enumerate(self.fields):
            if self.media[c] + self.additive[c] == 0.0:
                out.append(None)
                continue
            box = points if to_box is None else points @ to_box[:3, :3].T + to_box[:3, 3]
            gradient = field.gradient(box)
            if to_box is not None:
                gradient = gradient @ to_box[:3, :3]
            out.append(self.shading.affine(gradient, direction, points, field.finest_voxel if voxel is None else voxel))
        return out

    def emission(self, s: np.ndarray, shades: list | None = None):
        """At values s (..., C), lit by ``shades`` (:meth:`shades`; None: unlit): the extinction
        of the media (...), their light and the additive channels' per unit length (..., 3) each."""
        tau = np.zeros(s.shape[:-1])
        media = np.zeros(s.shape[:-1] + (3,))
        glow = np.zeros(s.shape[:-1] + (3,))
        for c in range(s.shape[-1]):
            if self.media[c] + self.additive[c] == 0.0:
                continue
            e = self.styles[c].tf.emission_extinction(s[..., c], self.units[c])
            if shades is not None:
                scale, offset, factor = shades[c]
                e = np.concatenate([e[..., :3] * scale + offset, (e[..., 3] * factor)[..., None]], axis=-1)
            tau = tau + self.media[c] * e[..., 3]
            media = media + (self.media[c] * e[..., 3])[..., None] * e[..., :3]
            glow = glow + (self.additive[c] * e[..., 3])[..., None] * e[..., :3]
        return tau, media, glow

    def projections(self, peak: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The premultiplied projections (n, C, 4) of the channels at their peaks s (n, C),
        each times its weight (0: none)."""
        out = np.zeros(peak.shape + (4,))
        for c in np.flatnonzero(weights):
            rgba = self.styles[c].tf.rgba(peak[:, c])
            out[:, c] = weights[c] * np.concatenate([rgba[:, :3] * rgba[:, 3:], rgba[:, 3:]], axis=1)
        return out

    def projection_weights(self, compositing: str) -> np.ndarray:
        """Per channel: the weight of its projection (every shown channel's where the whole
        frame is a mip, else the mip channels')."""
        if compositing == "mip":
            return np.array([style.weight if style.shown else 0.0 for style in self.styles])
        return self.mip

    def cap(self, s: np.ndarray, caps: np.ndarray) -> np.ndarray:
        """Premultiplied RGBA (n, 4) of the caps ``caps`` (n,) at values s (n, C): opaque, "tf"
        the media and additive channels' colours weighted by their extinctions (where that is
        above zero), "grey" the largest s of the shown channels; 0 where uncapped."""
        emitting = self.media + self.additive
        tau = np.zeros(s.shape[0])
        light = np.zeros((s.shape[0], 3))
        for c in np.flatnonzero(emitting):
            e = self.styles[c].tf.emission_extinction(s[:, c], self.units[c])
            tau = tau + emitting[c] * e[:, 3]
            light = light + (emitting[c] * e[:, 3])[:, None] * e[:, :3]
        grey = caps == CAPS.index("grey")
        shown = grey | ((caps == CAPS.index("tf")) & (tau > 0.0))
        rgb = np.where(grey[:, None], s[:, self.shown].max(axis=1)[:, None],
                       light / np.where(tau > 0.0, tau, 1.0)[:, None])
        return np.where(shown[:, None], np.concatenate([rgb, np.ones((s.shape[0], 1))], axis=1), 0.0)

    def _finish(self, acc: np.ndarray, peak: np.ndarray, compositing: str) -> np.ndarray:
        """``acc`` with the projections at the channels' peaks (n, C; -inf: the ray kept
        nothing, no projection) added."""
        weights = self.projection_weights(compositing)
        if not weights.any():
            return acc
        kept = np.isfinite(peak)
        projections = self.projections(np.where(kept, peak, 0.0), weights) * kept[..., None]
        return add_projections(acc, projections)

    def _interval(self, origin, direction, t0, t1, steps: int, compositing: str, block: int = 64):
        """RGBA (n, 4) of [t0, t1] by ``steps`` midpoint steps with exact attenuation per step,
        and the channels' peaks there (n, C)."""
        n = origin.shape[0]
        h = np.maximum(t1 - t0, 0.0) / steps
        colour = np.zeros((n, 3))
        transmittance = np.ones(n)
        peak = np.maximum(self.values(origin + direction * t0[:, None]),
                          self.values(origin + direction * t1[:, None]))
        for start in range(0, steps, block):
            k = np.arange(start, min(start + block, steps)) + 0.5
            t = t0[:, None] + h[:, None] * k[None, :]
            points = origin[:, None, :] + direction[:, None, :] * t[..., None]
            s = self.values(points)
            peak = np.maximum(peak, s.max(axis=1))
            if compositing == "mip":
                continue
            tau, media, glow = self.emission(s, self.shades(points, direction[:, None, :]))
            light = media + glow
            a = -np.expm1(-tau * h[:, None])
            # the light of a step: its emission per unit times the integral of its own transmittance
            length = np.where(tau > 0.0, a / np.where(tau > 0.0, tau, 1.0), h[:, None])
            before = np.cumprod(np.concatenate([np.ones((n, 1)), 1.0 - a[:, :-1]], axis=1), axis=1)
            colour += np.einsum("nk,nkc->nc", transmittance[:, None] * before * length, light)
            transmittance = transmittance * before[:, -1] * (1.0 - a[:, -1])
        return np.concatenate([colour, (1.0 - transmittance)[:, None]], axis=1), peak

    def _kept_rays(self, kept: KeptIntervals, compositing: str, origin, direction, interval):
        """The kept intervals composited in ray order behind their caps, the projections added:
        ``interval(mask, i, o, r, a, b)`` gives interval i's RGBA and peaks of the rays in mask.
        A ray stops at an opaque cap (its value there its last peak), as the shader's."""
        n = origin.shape[0]
        acc = np.zeros((n, 4))
        peak = np.full((n, len(self.styles)), -np.inf)
        going = np.ones(n, dtype=bool)
        for i in range(kept.spans.shape[1]):
            mask = ~kept.empty[:, i] & going
            if not mask.any():
                continue
            o, r = origin[mask], direction[mask]
            a, b = kept.spans[mask, i, 0], kept.spans[mask, i, 1]
            front = acc[mask]
            capped = np.zeros(o.shape[0], dtype=bool)
            if compositing != "mip":
                at_face = self.values(o + r * a[:, None])
                cap = self.cap(at_face, kept.face_caps[mask, i])
                capped = cap[:, 3] > 0.0
                front = front + (1.0 - front[:, 3:]) * cap
            rgba, reached = interval(mask, i, o, r, a, b)
            if capped.any():
                reached = np.where(capped[:, None], at_face, reached)
            acc[mask] = front + (1.0 - front[:, 3:]) * rgba
            peak[mask] = np.maximum(peak[mask], reached)
            going[np.flatnonzero(mask)[capped]] = False
        return self._finish(acc, peak, compositing)

    def integrate_kept(self, origin, direction, kept: KeptIntervals, steps: int, compositing: str) -> np.ndarray:
        """RGBA (n, 4) of the rays' kept intervals, each by ``steps`` midpoint steps."""
        return self._kept_rays(kept, compositing, origin, direction,
                               lambda mask, i, o, r, a, b: self._interval(o, r, a, b, steps, compositing))

    def integrate(self, origin, direction, t0, t1, steps: int, compositing: str) -> np.ndarray:
        """RGBA (n, 4) of the rays over [t0, t1] by ``steps`` midpoint steps."""
        return self.integrate_kept(origin, direction, Cuts().kept(origin, direction, t0, t1), steps, compositing)

    def _segments(self, s: np.ndarray, t: np.ndarray, classification: str, compositing: str,
                  shades: list | None = None) -> np.ndarray:
        """RGBA (n, k) front to back of the segments between boundaries t (n, k + 1) with values
        s (n, k + 1, C): the media and additive channels pre-integrated per channel and combined,
        or classified at each segment's front; ``shades`` (:meth:`shades` at the boundaries)
        light each channel: post by its front's, pre-integration by the mean of its two ends'
        (as core/lighting.py's affine model lights one channel's segment)."""
        length = t[:, 1:] - t[:, :-1]
        if compositing == "mip":
            return np.zeros(length.shape + (4,))
        if classification == "post":
            # the front sample's, the additive light unattenuated within its segment
            fronts = None if shades is None else [None if v is None else tuple(x[:, :-1] for x in v) for v in shades]
            tau, media, glow = self.emission(s[:, :-1], fronts)
            alpha = -np.expm1(-tau * length)
            scale = np.where(tau > 0.0, alpha / np.where(tau > 0.0, tau, 1.0), length)
            light = media * scale[..., None] + glow * length[..., None]
            return np.concatenate([light, alpha[..., None]], axis=-1)
        own = np.zeros(length.shape + (len(self.styles), 4))
        for i in self.shown:
            if self.media[i] + self.additive[i] > 0.0:
                own[..., i, :] = preintegrated_segments(self.styles[i].tf, self.units[i], s[:, :-1, i],
                                                        s[:, 1:, i], length)
                if shades is not None:
                    scale, offset, factor = (0.5 * (v[:, :-1] + v[:, 1:]) for v in shades[i])
                    c = _scaled_opacity(own[..., i, :], factor)
                    own[..., i, :] = np.concatenate([c[..., :3] * scale + c[..., 3:] * offset, c[..., 3:]], axis=-1)
        return combine_segments(own, self.media, self.additive)

    def march(self, o, r, anchor: np.ndarray, kept: KeptIntervals, d: float, classification: str,
              compositing: str) -> np.ndarray:
        """RGBA (n, 4) front to back over each kept interval's segments on the ray's grid
        (boundaries anchor + j d inside it, its ends exactly): the shader's discretisation, the
        mip channels' peaks over the boundaries."""
        def interval(mask, i, oi, ri, a, b):
            first = np.floor((a - anchor[mask]) / d)
            segments = max(int(np.max(np.ceil((b - anchor[mask]) / d) - first)), 1)
            t = np.clip(anchor[mask][:, None] + d * (first[:, None] + np.arange(segments + 1)[None, :]),
                        a[:, None], b[:, None])
            points = oi[:, None, :] + ri[:, None, :] * t[..., None]
            s = self.values(points)
            c = self._segments(s, t, classification, compositing,
                               None if compositing == "mip" else self.shades(points, ri[:, None, :]))
            acc = np.zeros((oi.shape[0], 4))
            for j in range(c.shape[1]):
                acc = acc + (1.0 - acc[:, 3:]) * c[:, j]
            return acc, s.max(axis=1)
        return self._kept_rays(kept, compositing, o, r, interval)


def render_scene_reference(request: SceneRequest, size: tuple[int, int], tolerance: float = 2e-4,
                           min_steps: int = 64, max_steps: int = 4096) -> np.ndarray:
    """Premultiplied RGBA (H, W, 4) float64 of a frame of several volumes (core.scene), through
    pixel centres, row 0 at the top: each ray split exactly where each volume enters and
    leaves (SceneRequest.spans), each piece integrated by midpoint steps with exact attenuation,
    the present volumes' channels mixed at every sample (their extinctions, in each one's box
    units per frame unit, add; core.channels), each channel lit by the request's shading (its
    gradient moved from its box into frame space, the fade in its volume's voxel there:
    core/scene.py); steps per piece doubled from ``min_steps`` until no value moves by more
    than ``tolerance``."""
    mixtures = [Mixture(part.volume, part.channels, shading=request.shading) for part in request.parts]
    to_box, voxels = request.to_box, request.voxels

    def piece(origin, direction, t0, t1, weights, steps: int, block: int = 64) -> np.ndarray:
        n = origin.shape[0]
        h = np.maximum(t1 - t0, 0.0) / steps
        colour = np.zeros((n, 3))
        transmittance = np.ones(n)
        for start in range(0, steps, block):
            k = np.arange(start, min(start + block, steps)) + 0.5
            t = t0[:, None] + h[:, None] * k[None, :]
            points = origin[:, None, :] + direction[:, None, :] * t[..., None]
            tau, light = np.zeros(t.shape), np.zeros(t.shape + (3,))
            for v, (mixture, box) in enumerate(zip(mixtures, to_box, strict=True)):
                if not weights[:, v].any():
                    continue
                shades = mixture.shades(points, direction[:, None, :], box, voxels[v])
                v_tau, media, glow = mixture.emission(mixture.values(points @ box[:3, :3].T + box[:3, 3]), shades)
                weight = weights[:, v][:, None]
                tau = tau + weight * v_tau
                light = light + weight[..., None] * (media + glow)
            a = -np.expm1(-tau * h[:, None])
            length = np.where(tau > 0.0, a / np.where(tau > 0.0, tau, 1.0), h[:, None])
            before = np.cumprod(np.concatenate([np.ones((n, 1)), 1.0 - a[:, :-1]], axis=1), axis=1)
            colour += np.einsum("nk,nkc->nc", transmittance[:, None] * before * length, light)
            transmittance = transmittance * before[:, -1] * (1.0 - a[:, -1])
        return np.concatenate([colour, (1.0 - transmittance)[:, None]], axis=1)

    def integrate(origin, direction, t0, t1, steps):
        n = origin.shape[0]
        spans = request.spans(origin, direction, t0, t1)
        lengths = request.lengths(direction)
        ends = np.sort(np.concatenate([t0[:, None], t1[:, None],
                                       np.clip(spans.reshape(n, -1), t0[:, None], t1[:, None])], axis=1), axis=1)
        acc = np.zeros((n, 4))
        for j in range(ends.shape[1] - 1):
            a, b = ends[:, j], ends[:, j + 1]
            mid = 0.5 * (a + b)[:, None]
            present = (spans[..., 0] <= mid) & (mid < spans[..., 1]) & (b > a)[:, None]
            live = present.any(axis=1)
            if live.any():
                rgba = piece(origin[live], direction[live], a[live], b[live], present[live] * lengths[live], steps)
                acc[live] = acc[live] + (1.0 - acc[live, 3:]) * rgba
        return acc

    return _converged(request.extent, request.camera, size, integrate, tolerance, min_steps, max_steps)

def preintegrated_segments(tf: TransferFunction, unit: float, sf: np.ndarray, sb: np.ndarray,
                           length: np.ndarray, substeps: int = PREINT_SUBSTEPS) -> np.ndarray:
    """Premultiplied RGBA (..., 4) of segments of ``length`` over which s runs linearly from
    ``sf`` to ``sb``, by midpoint sub-steps of the continuous TF with exact attenuation."""
    colour = np.zeros(np.shape(sf) + (3,))
    transmittance = np.ones(np.shape(sf))
    h = length / substeps
    for i in range(substeps):
        e = tf.emission_extinction(sf + (sb - sf) * (i + 0.5) / substeps, unit)
        a = -np.expm1(-e[..., 3] * h)
        colour += (transmittance * a)[..., None] * e[..., :3]
        transmittance = transmittance * (1.0 - a)
    return np.concatenate([colour, (1.0 - transmittance)[..., None]], axis=-1)


def _scaled_opacity(c: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """The segment with its optical depth times ``factor`` (colour keeps its alpha ratio)."""
    alpha = np.minimum(c[..., 3], MAX_ALPHA)
    scaled = -np.expm1(factor * np.log1p(-alpha))
    ratio = np.where(alpha > 1e-12, scaled / np.maximum(alpha, 1e-300), factor)
    return np.concatenate([c[..., :3] * ratio[..., None], scaled[..., None]], axis=-1)


def render_segments(volume: Volume, tf: TransferFunction, camera: Camera, size: tuple[int, int],
                    samples: int, classification: str = "preint", shading: Shading | None = None,
                    filter: str = "linear", preint_at: str | None = None, cuts: Cuts | None = None,
                    cut_shading: bool = True, channels: tuple[ChannelStyle, ...] | None = None,
                    compositing: str = "ftb", adaptive: bool = ADAPTIVE_DEFAULT,
                    table_size: int | None = None) -> np.ndarray:
    """The shader's discretisation in float64: premultiplied RGBA (H, W, 4), front to back, one
    ray per pixel centre, no jitter or early termination, step d = diagonal / samples.

    'post' classifies the front sample of each segment; 'preint' integrates the continuous TF
    exactly over s linear from s_f to s_b. With ``shading`` post shades at the front sample,
    preint by ``preint_at``: 'ends' (trilinear's default, as the shader) the mean of its two
    ends' shading, 'mid' (tricubic's) the shading at its midpoint; the module docstring
    measures both. ``cuts``: each kept interval is marched on the ray's own grid (boundaries
    t0 + j d inside it, its ends exactly), as the shader's; caps and cut shading as
    render_reference's, a segment lit by the face where it starts within its reach.
    ``channels``: the styles of a multi-channel volume (``tf`` is not read; compositing "ftb" or
    "mip", the channels' model of core.channels); otherwise only "ftb". ``adaptive``: the
    adaptive_preint setting (by default its default), which applies to one channel's preint
    as in the ray caster: a segment whose value range meets a sharp cell of
    the TF's table of ``table_size`` entries (core.preintegration.meets_sharp; None: the
    settings' auto size, table_size_for(tf)) takes the value at its midpoint and is two half
    segments, composited.
    """
    if preint_at is None:
        preint_at = "ends" if filter == "linear" else "mid"
    if preint_at not in PREINT_AT:
        raise SettingsError(f"preint_at must be one of {', '.join(PREINT_AT)}; got {preint_at!r}")
    if classification not in ("post", "preint"):
        raise SettingsError(f"classification must be post or preint here; got {classification!r}")
    if not (isinstance(samples, int) and samples >= 1):
        raise SettingsError(f"samples must be a positive integer, got {samples!r}")
    if channels is not None:
        mixture = Mixture(volume, channels, filter, shading)
        origin, direction, t0, t1, hit = _rays(volume.extent, camera, size)
        o, r, a = origin[hit], direction[hit], t0[hit]
        out = np.zeros((size[0] * size[1], 4))
        out[hit] = mixture.march(o, r, a, _kept(cuts, o, r, a, t1[hit]), volume.diagonal / samples,
                                 classification, compositing)
        return out.reshape(size[1], size[0], 4)
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume.extent, camera, size)
    field = make_field(volume, filter)
    unit = tf.resolve_unit(volume.default_unit)
    d = volume.diagonal / samples
    shade = shading if shading is not None and shading.active else None
    out = np.zeros((width * height, 4))
    o, r, ta = origin[hit], direction[hit], t0[hit]
    split = adaptive and classification == "preint"
    sharp = sharp_prefix(sharp_cells(tf.table(table_size or table_size_for(tf), unit), d)) if split else None
    kept = _kept(cuts, o, r, ta, t1[hit])
    acc = np.zeros((o.shape[0], 4))
    for i in range(kept.spans.shape[1]):
        mask, sub, oi, ri, a, b = _interval_rays(kept, i, o, r)
        if not mask.any():
            continue
        front = acc[mask]
        front = front + (1.0 - front[:, 3:]) * _caps(field, tf, sub, i, oi, ri, shade, cut_shading)
        face = _face_light(field, sub, i, shade, cut_shading)
        acc[mask] = _march_segments(field, tf, unit, oi, ri, ta[mask], a, b, d, classification, shade, preint_at,
                                    face, front, sharp)
    out[hit] = acc
    return out.reshape(height, width, 4)


def _march_segments(field, tf, unit, o, r, anchor, a, b, d, classification, shade, preint_at,
                    face: FaceLight | None, acc: np.ndarray, sharp: np.ndarray | None = None,
                    block: int = 32) -> np.ndarray:
    """[a, b] of each ray marched front to back behind ``acc``, on the boundaries anchor + j d
    clipped to [a, b] (segments outside it have no length and add nothing); ``sharp``: the
    sharp cells' running count (core.preintegration.sharp_prefix) where preint segments that
    meet them split at their midpoint into two halves, each lit on its own (as the shader's
    pieces: by its segment's ends' shading, or at its own midpoint), composited."""
    first = np.floor((a - anchor) / d)
    segments = int(np.max(np.ceil((b - anchor) / d) - first))
    for start in range(0, segments, block):
        k = np.arange(start, min(start + block, segments) + 1)
        t = np.clip(anchor[:, None] + d * (first[:, None] + k[None, :]), a[:, None], b[:, None])
        points = o[:, None, :] + r[:, None, :] * t[..., None]
        s = field(points)
        length = t[:, 1:] - t[:, :-1]
        if classification == "post":
            emission, tau = _shaded_samples(field, tf, unit, points[:, :-1], r[:, None, :], shade, t[:, :-1], face)
            alpha = -np.expm1(-tau * length)
            c = np.concatenate([emission * alpha[..., None], alpha[..., None]], axis=-1)
        else:
            c = preintegrated_segments(tf, unit, s[:, :-1], s[:, 1:], length)
            split = np.zeros(length.shape, dtype=bool) if sharp is None else meets_sharp(sharp, s[:, :-1], s[:, 1:])
            if split.any():
                # the split segments' halves through the midpoint, each lit as the shader lights its pieces
                mid, t_mid = 0.5 * (points[:, :-1] + points[:, 1:]), 0.5 * (t[:, :-1] + t[:, 1:])
                s_mid = field(mid)
                front = preintegrated_segments(tf, unit, s[:, :-1], s_mid, 0.5 * length)
                back = preintegrated_segments(tf, unit, s_mid, s[:, 1:], 0.5 * length)
            if shade is not None:
                ends = None
                if preint_at == "ends":
                    terms = shade.affine(field.gradient(points), r[:, None, :], points, field.finest_voxel)
                    ends = [0.5 * (v[:, :-1] + v[:, 1:]) for v in terms]
                c = _lit_preint(c, field, shade, r, points[:, :-1], points[:, 1:], t[:, :-1], ends, face)
                if split.any():
                    front = _lit_preint(front, field, shade, r, points[:, :-1], mid, t[:, :-1], ends, face)
                    back = _lit_preint(back, field, shade, r, mid, points[:, 1:], t_mid, ends, face)
            if split.any():
                c = np.where(split[..., None], front + (1.0 - front[..., 3:]) * back, c)
        for j in range(c.shape[1]):
            acc = acc + (1.0 - acc[:, 3:]) * c[:, j]
    return acc


def _lit_preint(c, field, shade, r, p0, p1, t0, ends, face: FaceLight | None) -> np.ndarray:
    """Pre-integrated pieces ``c`` (n, k, 4) from p0 to p1 (starting at t0) lit: by ``ends``, the
    mean of their segments' two ends' shading terms where given, else at their midpoints; a
    piece that starts within a cut face's reach by the face's normal."""
    if ends is not None:
        terms = ends
    else:
        mid = 0.5 * (p0 + p1)
        terms = list(shade.affine(field.gradient(mid), r[:, None, :], mid, field.finest_voxel))
    if face is not None:
        lit = t0 < face.until[:, None]
        normals = np.broadcast_to(-face.normal[:, None, :] * FACE_GRADIENT, p0.shape)
        faced = shade.affine(normals, r[:, None, :], p0, field.finest_voxel)
        terms = [np.where(lit[..., None] if v.ndim == 3 else lit, f, v) for v, f in zip(terms, faced, strict=True)]
    scale, offset, factor = terms
    c = _scaled_opacity(c, factor)
    return np.concatenate([c[..., :3] * scale + c[..., 3:] * offset, c[..., 3:]], axis=-1)


def render_isosurface(volume: Volume, camera: Camera, size: tuple[int, int], iso: float,
                      color: tuple[float, float, float] = (1.0, 1.0, 1.0),
                      shading: Shading | None = None, filter: str = "linear", cuts: Cuts | None = None,
                      cut_shading: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(premultiplied RGBA (H, W, 4), depth (H, W)) of the surface s = ``iso`` (windowed s in
    (0, 1)): the first point along each ray where s >= iso (the entry point itself when s is
    already there), found with steps of half a voxel and refined by bisection to far below a
    voxel. Its colour is ``color`` lit by ``shading`` (unlit when None), opacity 1. depth is
    the ray distance from the camera's near plane in box units, +inf where a ray misses.
    ``cuts``: the first hit over the kept intervals in ray order; where one starts on a cut face
    with s already past iso, the face is the surface, lit by its normal with ``cut_shading``."""
    if not (isinstance(iso, (int, float)) and 0.0 < iso < 1.0):
        raise SettingsError(f"iso value must lie in (0, 1) (windowed s), got {iso!r}")
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume.extent, camera, size)
    field = make_field(volume, filter)
    step = ISO_STEP_VOXELS * float(np.min(volume.extent / np.array(volume.dims)))
    o, r = origin[hit], direction[hit]
    kept = _kept(cuts, o, r, t0[hit], t1[hit])
    found = np.zeros(o.shape[0], dtype=bool)
    surface = np.zeros(o.shape[0])  # the hit's distance where found
    gradient = np.zeros(o.shape)
    for i in range(kept.spans.shape[1]):
        mask = ~found & ~kept.empty[:, i]
        if not mask.any():
            continue
        ta, tb = kept.spans[mask, i, 0], kept.spans[mask, i, 1]
        hits, at, at_entry = _first_hit(field, o[mask], r[mask], ta, tb, iso, step)
        points = o[mask] + r[mask] * at[:, None]
        normal = field.gradient(points)
        if cut_shading:
            faced = at_entry & (kept.face_caps[mask, i] != NO_FACE)
            normal = np.where(faced[:, None], -kept.face_normals[mask, i] * FACE_GRADIENT, normal)
        found[mask] = hits
        surface[mask] = np.where(hits, at, surface[mask])
        gradient[mask] = np.where(hits[:, None], normal, gradient[mask])
    points = o + r * surface[:, None]
    rgb = np.broadcast_to(np.asarray(color, dtype=np.float64), points.shape)
    if shading is not None and shading.model != "none":
        scale, offset, _ = shading.affine(gradient, r, points, field.finest_voxel)
        rgb = rgb * scale + offset
    rgba = np.where(found[:, None], np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1), 0.0)
    image = np.zeros((width * height, 4))
    depth = np.full(width * height, np.inf)
    image[hit] = rgba
    depth[hit] = np.where(found, surface, np.inf)
    return image.reshape(height, width, 4), depth.reshape(height, width)


def _first_hit(field, o, r, ta, tb, iso: float, step: float):
    """(found, t, at_entry) per ray: the first t in [ta, tb] where s >= iso, by steps of ``step``
    from ta and bisection (ta itself where s is there already: at_entry)."""
    steps = int(np.ceil((tb - ta).max() / step)) + 1 if ta.size else 0
    lo, hi = ta.copy(), ta.copy()  # s(lo) < iso <= s(hi) once found
    at_entry = field(o + r * ta[:, None]) >= iso
    found = at_entry.copy()
    previous = ta.copy()
    for j in range(1, steps + 1):
        t = np.minimum(ta + j * step, tb)
        new = ~found & (field(o + r * t[:, None]) >= iso)
        lo = np.where(new, previous, lo)
        hi = np.where(new, t, hi)
        found |= new
        previous = t
        if found.all():
            break
    refine = found & ~at_entry
    for _ in range(ISO_BISECTIONS):
        mid = 0.5 * (lo + hi)
        above = field(o + r * mid[:, None]) >= iso
        hi = np.where(refine & above, mid, hi)
        lo = np.where(refine & ~above, mid, lo)
    return found, hi, at_entry
