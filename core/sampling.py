"""No more samples than the scene needs: an estimate, from the transfer function's sharpness
and the data's resolution, of the fewest samples per pixel that reach a target image error.

The model (docs/BENCHMARKS.md, section 7, shows how close it lands to the measured minimum):

* sigma(s) = max over the premultiplied channels (L alpha, alpha) of |d/ds|: how sharp the TF
  is at s (alpha is the opacity per unit length, so sigma is independent of the sample count).
* Over the voxels the TF can see (sigma > 0), weighted by sigma, two rates per box unit:
  post-classification samples the classified signal, which changes along a ray at
  sigma |grad s|; pre-integration integrates the TF exactly but assumes s linear between two
  samples, and trilinear data bends once per voxel crossed, by |Hessian| h (h = voxel size),
  so its error grows with sigma |H| h.
* samples = c diagonal rate (target_ref / target)^(1 / p), with the error order p measured by
  the accuracy sweep (about 1.3 for post, 1 for pre-integration).
* The Taylor opacity (alpha = tau d) adds a first-order bias of ~tau d / 2 per segment: a
  term proportional to the TF's largest extinction, combined in quadrature.

The constants were fitted to the accuracy sweep of ``python -m core bench`` (FITTED_ON: Bucky,
Daisy and the Engine, Bonsai and Orange stand-ins, default camera): on such scenes expect the
estimate within about 1.5x of the measured minimum, within 2x for most; the Taylor opacity's
term is the roughest (several times too many samples on a small object). It assumes the volume
fills most of the image; a small object in a big empty frame needs fewer samples than estimated.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from .errors import SettingsError
from .settings import MAX_SAMPLES, RenderSettings, table_size_for
from .transfer import MAX_ALPHA, TransferFunction
from .volume import Volume

TARGET_RMSE = 1e-2
# the scenes of the bench's accuracy sweep the constants below were fitted to (default camera,
# each dataset's haze + shell TF); the bench shows the others as checks
FITTED_ON = ("bucky", "daisy", "engine", "bonsai", "orange")
_TARGET_REF = 1e-2  # the error at which the constants below were fitted
# samples = C * diagonal * rate at the reference target (fitted, see the module docstring)
C_POST = 1.07
C_PREINT = 0.29
C_TAYLOR = 2.0
# error order in 1 / samples (accuracy sweep): post ~ S^-1.3, pre-integration ~ S^-1
P_POST = 1.3
P_PREINT = 1.0
MIN_SAMPLES = 16
_MAX_POINTS = 1_500_000  # voxels looked at: a strided subset of big volumes
_GRID = 4097
_cache: OrderedDict = OrderedDict()


def scene_rates(volume: Volume, tf: TransferFunction, window: tuple[float, float] | None = None) -> dict:
    """The rates the estimate is built on (per box unit), for the value window in force
    (``window``, else the volume's own), cached per volume version, window and TF: ``post``
    (sigma |grad s|), ``preint`` (sigma |H| h), ``tau_max`` (largest extinction) and
    ``visible`` (fraction of the voxels looked at that the TF can see)."""
    window = volume.window if window is None else window
    key = (id(volume), volume.version, tuple(window), tf.key)
    if key in _cache:
        _cache.move_to_end(key)
        return _cache[key]
    grid = np.linspace(0.0, 1.0, _GRID)
    rgba = tf.rgba(grid)
    premultiplied = np.concatenate([rgba[:, :3] * rgba[:, 3:], rgba[:, 3:]], axis=1)
    sharpness = np.abs(np.gradient(premultiplied, grid, axis=0)).max(axis=1)
    unit = tf.resolve_unit(volume.default_unit)
    tau_max = float(-math.log1p(-min(float(rgba[:, 3].max()), MAX_ALPHA)) / unit)

    s, grad, hessian = _field_derivatives(volume, window)
    sigma = np.interp(s, grid, sharpness)
    seen = sigma > 0
    h = float(np.min(np.asarray(volume.extent) / np.asarray(volume.dims)))
    if not seen.any():
        rates = {"post": 0.0, "preint": 0.0, "tau_max": tau_max, "visible": 0.0}
    else:
        w = sigma[seen]
        rates = {"post": float(np.sum(w * w * grad[seen]) / np.sum(w)),
                 "preint": float(np.sum(w * w * hessian[seen]) / np.sum(w)) * h,
                 "tau_max": tau_max, "visible": float(seen.mean())}
    _cache[key] = rates
    while len(_cache) > 8:
        _cache.popitem(last=False)
    return rates


def _field_derivatives(volume: Volume, window: tuple[float, float]):
    """s, |grad s| and |Hessian| (diagonal terms) in box units at a strided set of interior
    voxels, by central differences of the voxel values through ``window`` (in data units)."""
    data = np.asarray(volume.data)
    nz, ny, nx = data.shape
    if min(nz, ny, nx) < 3:
        z = np.zeros(1)
        return z, z, z
    stride = max(1, math.ceil(((nz - 2) * (ny - 2) * (nx - 2) / _MAX_POINTS) ** (1.0 / 3.0)))
    lo, hi = volume.to_stored(window)  # the voxels hold stored values
    spacing = np.asarray(volume.extent) / np.asarray(volume.dims)  # box units per voxel, (x, y, z)

    def at(dz: int, dy: int, dx: int) -> np.ndarray:
        block = data[1 + dz:nz - 1 + dz:stride, 1 + dy:ny - 1 + dy:stride, 1 + dx:nx - 1 + dx:stride]
        return np.clip((block.astype(np.float32) - lo) / (hi - lo), 0.0, 1.0).ravel()

    centre = at(0, 0, 0)
    grad2 = np.zeros_like(centre)
    hess2 = np.zeros_like(centre)
    for offset, h in (((0, 0, 1), spacing[0]), ((0, 1, 0), spacing[1]), ((1, 0, 0), spacing[2])):
        plus, minus = at(*offset), at(*(-o for o in offset))
        grad2 += ((plus - minus) / (2.0 * h)) ** 2
        hess2 += ((plus - 2.0 * centre + minus) / (h * h)) ** 2
    return centre, np.sqrt(grad2), np.sqrt(hess2)


def estimate_samples(volume: Volume, tf: TransferFunction, settings: RenderSettings | None = None,
                     target_rmse: float = TARGET_RMSE, window: tuple[float, float] | None = None) -> int:
    """The fewest samples per pixel (RenderSettings.samples) expected to bring the image within
    ``target_rmse`` (RMSE of premultiplied RGBA against the converged integral) for the
    classification and opacity of ``settings``; the other fields of ``settings`` are ignored
    except ``rays``: the result is a multiple of it, within the range RenderSettings accepts.
    window: the value window in force (default the volume's own).

    An estimate from the TF's sharpness and the data's resolution (see the module docstring),
    not a measurement: about a factor 1.5 either way on typical scenes. Fast enough for a UI
    (a strided subset of at most ~1.5 M voxels, cached per volume version and TF).
    """
    if not (isinstance(target_rmse, (int, float)) and target_rmse > 0):
        raise SettingsError(f"target_rmse must be a positive number, got {target_rmse!r}")
    settings = settings or RenderSettings()
    rates = scene_rates(volume, tf, window)
    diagonal = volume.diagonal
    scale = _TARGET_REF / target_rmse
    if settings.classification_mode.segments:  # pre-integration: the linear-segment error
        samples = C_PREINT * diagonal * rates["preint"] * scale ** (1.0 / P_PREINT)
    else:
        samples = C_POST * diagonal * rates["post"] * scale ** (1.0 / P_POST)
    if settings.opacity_mode.first_order:
        samples = math.hypot(samples, C_TAYLOR * diagonal * rates["tau_max"] * scale)
    rays = settings.rays
    samples = max(samples, MIN_SAMPLES, rays)
    return int(min(math.ceil(samples / rays) * rays, MAX_SAMPLES // rays * rays))


def resolve(settings: RenderSettings, volume: Volume | None, tf: TransferFunction,
            window: tuple[float, float] | None = None) -> RenderSettings:
    """``settings`` with every auto (None) field chosen for ``volume``, the value window in
    force (``window``, else the volume's own) and ``tf``: samples by :func:`estimate_samples`,
    table_size by core.settings.table_size_for. core.request.make_request calls it once a frame."""
    changes: dict = {}
    if settings.table_size is None:
        changes["table_size"] = table_size_for(tf)
    if settings.samples is None:
        changes["samples"] = estimate_samples(volume, tf, settings.replace(**changes), window=window)
    return settings.replace(**changes) if changes else settings
