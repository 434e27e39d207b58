"""A first render that shows the data: the value window and a starting transfer function from
the data's histogram, and a text histogram for ``python -m core info``.

The heuristic (``first_look``), on the histogram of the finite values (a strided subset of at
most MAX_VOXELS voxels; integer data one bin per value up to MAX_BINS values, else MAX_BINS
bins over the range):

1. Background. Scanned data mostly sits on an empty background at one end of the range (air,
   the zero of a simulation, the black of a microscope). If the fullest bin lies in the lowest
   or highest quarter of the range, it is background, with every bin between it and that end,
   and with the bins next to it on the other side while they still hold more than 1/8 of its
   count (its noise tail). The object lies on the other side. Otherwise (no dominant end bin)
   nothing is background and the object lies at the high end.
2. Window: the 0.5 and 99.5 percentiles of the non-background (foreground) values, so a few
   hot voxels do not squash the rest; if that span is under 1 % of the range (binary data),
   from the background's edge to the far end of the range.
3. Transfer function: an opacity ramp over the window, zero at the background's side (the
   background stays transparent) up to A on the far side, coloured blue - orange - near white.
   A makes the typical chord through the foreground optically thick: the foreground as a cube
   of side L = (foreground voxels)^(1/3) voxels, with the mean ramp weight w over its voxels,
   has optical depth about L w A' with A' = -ln(1 - A) per voxel (the TF's unit); A' is set to
   TARGET_DEPTH / (L w) (95 % opacity), A clamped to [MIN_ALPHA, MAX_START_ALPHA].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .transfer import ControlPoint, TransferFunction
from .volume import Volume

MAX_VOXELS = 2_000_000
MAX_BINS = 4096
FLOAT_BINS = 256
END_SHARE = 0.25  # the fullest bin counts as background within this share of the range's ends
TAIL_SHARE = 1.0 / 8.0  # neighbours above this share of the background bin's count are its tail
PERCENTILES = (0.5, 99.5)
MIN_SPAN = 0.01  # of the value range
TARGET_DEPTH = 3.0  # optical depth of the typical chord: 1 - e^-3 = 95 % opacity
MIN_ALPHA, MAX_START_ALPHA = 0.002, 0.9
RAMP_COLORS = ((0.20, 0.40, 1.00), (1.00, 0.60, 0.20), (1.00, 0.95, 0.85))


@dataclass(frozen=True)
class Histogram:
    """Voxel counts per bin; ``edges`` (bins + 1) in the data's own units."""

    counts: np.ndarray
    edges: np.ndarray

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.edges[:-1] + self.edges[1:])


@dataclass(frozen=True)
class FirstLook:
    """What :func:`first_look` found: the window, the starting TF and the split it is built on."""

    window: tuple[float, float]
    transfer_function: TransferFunction
    histogram: Histogram
    background: tuple[float, float] | None  # value range of the background, data units
    object_high: bool  # the object lies above the background (else below)
    foreground_share: float


def _stride(volume: Volume) -> int:
    return max(1, math.ceil((volume.data.size / MAX_VOXELS) ** (1.0 / 3.0)))


def sample_values(volume: Volume) -> np.ndarray:
    """The finite values (data units, float64) of a strided subset of at most MAX_VOXELS voxels."""
    data = np.asarray(volume.data)
    stride = _stride(volume)
    values = data[::stride, ::stride, ::stride].astype(np.float64).ravel() - volume.value_offset
    return values[np.isfinite(values)]


def window_counts(volume: Volume, window: tuple[float, float], bins: int) -> np.ndarray:
    """Voxel counts of :func:`sample_values` in ``bins`` equal ranges across ``window`` (data
    units): the histogram under a transfer function's s axis (values outside are left out)."""
    lo, hi = (float(v) for v in window)
    counts, _ = np.histogram(sample_values(volume), bins=bins, range=(lo, hi))
    return counts


def _histogram(volume: Volume, values: np.ndarray) -> Histogram:
    if values.size == 0:
        return Histogram(np.zeros(1, dtype=np.int64), np.array([0.0, 1.0]))
    lo, hi = float(values.min()), float(values.max())
    integer = volume.data.dtype.kind in "ui" and float(volume.value_offset).is_integer()
    if integer and hi - lo + 1 <= MAX_BINS:
        edges = np.arange(lo, hi + 2.0) - 0.5
    else:
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, FLOAT_BINS + 1)
    counts, _ = np.histogram(values, bins=edges)
    return Histogram(counts, edges)


def first_look(volume: Volume) -> FirstLook:
    """The window and starting transfer function of the module's heuristic."""
    values = sample_values(volume)
    histogram = _histogram(volume, values)
    counts, edges = histogram.counts, histogram.edges
    n = counts.size
    peak = int(np.argmax(counts))
    background = None
    object_high = True
    foreground = values
    if n >= 4 and counts[peak] > 0 and (peak < END_SHARE * n or peak >= (1.0 - END_SHARE) * n):
        object_high = peak < END_SHARE * n
        step = 1 if object_high else -1
        edge = peak
        while 0 <= edge + step < n and counts[edge + step] > TAIL_SHARE * counts[peak]:
            edge += step
        if object_high:
            background = (float(edges[0]), float(edges[edge + 1]))
            foreground = values[values >= background[1]]
        else:
            background = (float(edges[edge]), float(edges[-1]))
            foreground = values[values < background[0]]
        if foreground.size == 0:  # all background: nothing to single out
            background, object_high, foreground = None, True, values
    window = _window(volume, values, foreground, background, object_high)
    hinted = volume.metadata.get("first_look_window")  # a format's own (an MRC map's sigma levels)
    if hinted is not None:
        window, object_high, foreground = hinted, True, values[values >= hinted[0]]
    tf = _ramp(volume, foreground, window, object_high)
    return FirstLook(window, tf, histogram, background, object_high,
                     float(foreground.size / max(values.size, 1)))


def _window(volume: Volume, values: np.ndarray, foreground: np.ndarray,
            background: tuple[float, float] | None, object_high: bool) -> tuple[float, float]:
    if values.size == 0:
        return volume.default_window()
    full_lo, full_hi = float(values.min()), float(values.max())
    if full_hi <= full_lo:
        return volume.default_window()
    lo, hi = (float(v) for v in np.percentile(foreground, PERCENTILES))
    if hi - lo < MIN_SPAN * (full_hi - full_lo):
        if background is None:
            lo, hi = full_lo, full_hi
        elif object_high:
            lo, hi = background[1], full_hi
        else:
            lo, hi = full_lo, background[0]
    if hi <= lo:
        return volume.default_window()
    return (lo, hi)


def _ramp(volume: Volume, foreground: np.ndarray, window: tuple[float, float],
          object_high: bool) -> TransferFunction:
    lo, hi = window
    s = np.clip((foreground - lo) / (hi - lo), 0.0, 1.0) if foreground.size else np.zeros(1)
    weight = s if object_high else 1.0 - s
    mean_weight = max(float(weight.mean()), 1e-3)
    voxels = max(foreground.size, 1) * _stride(volume) ** 3  # the subset stands for stride^3 each
    side = max(voxels ** (1.0 / 3.0), 1.0)
    depth_per_voxel = TARGET_DEPTH / (side * mean_weight)
    alpha = float(np.clip(-math.expm1(-depth_per_voxel), MIN_ALPHA, MAX_START_ALPHA))
    low, mid, high = RAMP_COLORS
    if object_high:
        points = [ControlPoint(0.0, low, 0.0), ControlPoint(0.5, mid, alpha / 2), ControlPoint(1.0, high, alpha)]
    else:
        points = [ControlPoint(0.0, high, alpha), ControlPoint(0.5, mid, alpha / 2), ControlPoint(1.0, low, 0.0)]
    return TransferFunction(points, name="first look")


def text_histogram(volume: Volume, rows: int = 16, width: int = 40) -> str:
    """A small log-scaled text histogram over ``rows`` value ranges, with the first-look window
    marked: one line per range, ``lo .. hi  bar  share``."""
    look = first_look(volume)
    histogram = look.histogram
    edges = np.linspace(histogram.edges[0], histogram.edges[-1], rows + 1)
    index = np.clip(np.searchsorted(edges, histogram.centres, side="right") - 1, 0, rows - 1)
    counts = np.bincount(index, weights=histogram.counts, minlength=rows)
    total = max(counts.sum(), 1.0)
    top = math.log1p(max(counts.max(), 1.0))
    lo, hi = look.window
    lines = []
    for i in range(rows):
        bar = "#" * round(width * math.log1p(counts[i]) / top)
        mark = " <" if edges[i + 1] > lo and edges[i] < hi else ""
        lines.append(f"  {edges[i]:>10.4g} .. {edges[i + 1]:<10.4g} {bar:<{width}} {counts[i] / total:7.2%}{mark}")
    lines.append(f"  (log scale; < marks the first-look window {lo:g} .. {hi:g})")
    return "\n".join(lines)
