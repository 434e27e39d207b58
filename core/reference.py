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
"""

from __future__ import annotations

import warnings
from functools import cached_property

import numpy as np

from .camera import Camera
from .errors import SettingsError
from .gradient import central_differences
from .isosurface import ISO_BISECTIONS, ISO_STEP_VOXELS
from .lighting import Shading
from .settings import mode_of
from .transfer import MAX_ALPHA, TransferFunction
from .tricubic import FILTERS, bspline_coefficients, tricubic
from .volume import Volume

PREINT_SUBSTEPS = 64  # midpoint sub-steps of one pre-integrated segment (s linear inside it)
# where render_segments takes a pre-integrated segment's gradient: the mean of its ends' or at its midpoint
PREINT_AT = ("ends", "mid")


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


def _shaded_samples(field, tf, unit, points, direction, shading):
    """L (shaded, (..., 3)) and tau (..., ) at points seen along direction."""
    e = tf.emission_extinction(field(points), unit)
    if shading is None or not shading.active:
        return e[..., :3], e[..., 3]
    scale, offset, factor = shading.affine(field.gradient(points), direction, points, field.finest_voxel)
    return e[..., :3] * scale + offset, e[..., 3] * factor


def _integrate(field, tf, unit, origin, direction, t0, t1, steps, compositing, shading=None, block=64):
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
            emission, tau = _shaded_samples(field, tf, unit, points, direction[:, None, :], shading)
        a = -np.expm1(-tau * h[:, None])
        before = np.cumprod(np.concatenate([np.ones((n, 1)), 1.0 - a[:, :-1]], axis=1), axis=1)
        w = transmittance[:, None] * before * a
        colour += np.einsum("nk,nkc->nc", w, emission)
        transmittance = transmittance * before[:, -1] * (1.0 - a[:, -1])
    if compositing == "mip":
        peak = np.maximum(peak, field(origin + direction * t1[:, None]))
        rgba = tf.rgba(peak)
        out = np.concatenate([rgba[:, :3] * rgba[:, 3:], rgba[:, 3:]], axis=1)
        return np.where((length > 0)[:, None], out, 0.0)
    return np.concatenate([colour, (1.0 - transmittance)[:, None]], axis=1)


def _rays(volume: Volume, camera: Camera, size: tuple[int, int]):
    width, height = size
    origin, direction = camera.pixel_rays(width, height)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    t0, t1 = box_intersection(origin, direction, volume.extent)
    return origin, direction, t0, t1, t1 > t0


def render_reference(volume: Volume, tf: TransferFunction, camera: Camera, size: tuple[int, int],
                     compositing: str = "ftb", tolerance: float = 2e-4, min_steps: int = 256,
                     max_steps: int = 16384, shading: Shading | None = None,
                     filter: str = "linear") -> np.ndarray:
    """Premultiplied RGBA (H, W, 4) float64 through pixel centres, row 0 at the top.

    Front-to-back and back-to-front are the same integral here; 'mip' takes the maximum.
    Steps per ray double from ``min_steps`` until no channel moves by more than ``tolerance``.
    ``shading`` lights the emission by the gradient (not with 'mip', which shows the TF at the
    maximum); ``filter`` 'linear' (trilinear) or 'cubic' (prefiltered tricubic B-spline).
    """
    if shading is not None and shading.active and not mode_of("compositing", compositing).lit:
        raise SettingsError(f"shading does not apply to {compositing} compositing (it shows the maximum only)")
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume, camera, size)
    field = make_field(volume, filter)
    unit = tf.resolve_unit(volume.default_unit)
    out = np.zeros((width * height, 4))
    if hit.any():
        shade = shading if shading is not None and shading.active else None
        args = (field, tf, unit, origin[hit], direction[hit], t0[hit], t1[hit])
        steps = min_steps
        image = _integrate(*args, steps, compositing, shade)
        while steps < max_steps:
            steps *= 2
            finer = _integrate(*args, steps, compositing, shade)
            change = np.abs(finer - image).max()
            image = finer
            if change < tolerance:
                break
        else:
            warnings.warn(f"reference not converged at {steps} steps per ray (change {change:.2e})",
                          stacklevel=2)
        out[hit] = image
    return out.reshape(height, width, 4)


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
                    filter: str = "linear", preint_at: str | None = None) -> np.ndarray:
    """The shader's discretisation in float64: premultiplied RGBA (H, W, 4), front to back, one
    ray per pixel centre, no jitter or early termination, step d = diagonal / samples.

    'post' classifies the front sample of each segment; 'preint' integrates the continuous TF
    exactly over s linear from s_f to s_b. With ``shading`` post shades at the front sample,
    preint by ``preint_at``: 'ends' (trilinear's default, as the shader) the mean of its two
    ends' shading, 'mid' (tricubic's) the shading at its midpoint; the module docstring
    measures both.
    """
    if preint_at is None:
        preint_at = "ends" if filter == "linear" else "mid"
    if preint_at not in PREINT_AT:
        raise SettingsError(f"preint_at must be one of {', '.join(PREINT_AT)}; got {preint_at!r}")
    if classification not in ("post", "preint"):
        raise SettingsError(f"classification must be post or preint here; got {classification!r}")
    if not (isinstance(samples, int) and samples >= 1):
        raise SettingsError(f"samples must be a positive integer, got {samples!r}")
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume, camera, size)
    field = make_field(volume, filter)
    unit = tf.resolve_unit(volume.default_unit)
    d = volume.diagonal / samples
    shade = shading if shading is not None and shading.active else None
    out = np.zeros((width * height, 4))
    o, r, ta, tb = origin[hit], direction[hit], t0[hit], t1[hit]
    segments = int(np.ceil((tb - ta).max() / d)) if hit.any() else 0
    acc = np.zeros((o.shape[0], 4))
    block = 32
    for start in range(0, segments, block):
        k = np.arange(start, min(start + block, segments) + 1)
        t = np.minimum(ta[:, None] + d * k[None, :], tb[:, None])  # boundaries, clipped at t1
        points = o[:, None, :] + r[:, None, :] * t[..., None]
        s = field(points)
        length = t[:, 1:] - t[:, :-1]
        if classification == "post":
            emission, tau = _shaded_samples(field, tf, unit, points[:, :-1], r[:, None, :], shade)
            alpha = -np.expm1(-tau * length)
            c = np.concatenate([emission * alpha[..., None], alpha[..., None]], axis=-1)
        else:
            c = preintegrated_segments(tf, unit, s[:, :-1], s[:, 1:], length)
            if shade is not None:
                if preint_at == "ends":
                    ends = shade.affine(field.gradient(points), r[:, None, :], points, field.finest_voxel)
                    scale, offset, factor = (0.5 * (v[:, :-1] + v[:, 1:]) for v in ends)
                else:
                    mid = 0.5 * (points[:, :-1] + points[:, 1:])
                    scale, offset, factor = shade.affine(field.gradient(mid), r[:, None, :], mid, field.finest_voxel)
                c = _scaled_opacity(c, factor)
                c = np.concatenate([c[..., :3] * scale + c[..., 3:] * offset, c[..., 3:]], axis=-1)
        for j in range(c.shape[1]):
            acc += (1.0 - acc[:, 3:]) * c[:, j]
    out[hit] = acc
    return out.reshape(height, width, 4)


def render_isosurface(volume: Volume, camera: Camera, size: tuple[int, int], iso: float,
                      color: tuple[float, float, float] = (1.0, 1.0, 1.0),
                      shading: Shading | None = None, filter: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """(premultiplied RGBA (H, W, 4), depth (H, W)) of the surface s = ``iso`` (windowed s in
    (0, 1)): the first point along each ray where s >= iso (the entry point itself when s is
    already there), found with steps of half a voxel and refined by bisection to far below a
    voxel. Its colour is ``color`` lit by ``shading`` (unlit when None), opacity 1. depth is
    the ray distance from the camera's near plane in box units, +inf where a ray misses."""
    if not (isinstance(iso, (int, float)) and 0.0 < iso < 1.0):
        raise SettingsError(f"iso value must lie in (0, 1) (windowed s), got {iso!r}")
    width, height = size
    origin, direction, t0, t1, hit = _rays(volume, camera, size)
    field = make_field(volume, filter)
    step = ISO_STEP_VOXELS * float(np.min(volume.extent / np.array(volume.dims)))
    o, r, ta, tb = origin[hit], direction[hit], t0[hit], t1[hit]
    steps = int(np.ceil((tb - ta).max() / step)) + 1 if hit.any() else 0
    found = np.zeros(o.shape[0], dtype=bool)
    lo, hi = ta.copy(), ta.copy()  # s(lo) < iso <= s(hi) once found
    inside_at_entry = field(o + r * ta[:, None]) >= iso
    found |= inside_at_entry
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
    refine = found & ~inside_at_entry
    for _ in range(ISO_BISECTIONS):
        mid = 0.5 * (lo + hi)
        above = field(o + r * mid[:, None]) >= iso
        hi = np.where(refine & above, mid, hi)
        lo = np.where(refine & ~above, mid, lo)
    depth_hit = np.where(found, hi, np.inf)
    points = o + r * np.where(found, hi, ta)[:, None]
    rgb = np.broadcast_to(np.asarray(color, dtype=np.float64), points.shape)
    if shading is not None and shading.model != "none":
        scale, offset, _ = shading.affine(field.gradient(points), r, points, field.finest_voxel)
        rgb = rgb * scale + offset
    rgba = np.where(found[:, None], np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1), 0.0)
    image = np.zeros((width * height, 4))
    depth = np.full(width * height, np.inf)
    image[hit] = rgba
    depth[hit] = depth_hit
    return image.reshape(height, width, 4), depth.reshape(height, width)
