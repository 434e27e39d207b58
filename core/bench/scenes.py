"""The synthetic scenes the stability sweeps, the failure catalogue, the --samples auto check
and the tests share: one smooth field (no noise, so every error is the method's, not the
data's) and the transfer-function factories of the sweeps. Shared here so that no section
imports another for its scenes."""

from __future__ import annotations

import numpy as np

from ..transfer import ControlPoint, TransferFunction, peak
from ..volume import Volume
from .datasets import cell_centres

PEAK_ALPHA = 0.9  # opacity per unit of the sharpness sweep's peak: an iso-surface-like shell
PEAK_COLOR = (1.0, 0.6, 0.25)
STEP_WIDTH = 1 / 32  # the step sweep's peak half-width
RED, BLUE = (1.0, 0.15, 0.1), (0.1, 0.3, 1.0)


def blobs(dims: tuple[int, int, int] = (64, 64, 64)) -> Volume:
    """A smooth float field of three overlapping Gaussian blobs, values in [0, 1]: the test bed
    of the stability sweeps (no noise, so every error is the method's, not the data's)."""
    w, h, d = dims
    x, y, z = cell_centres((d, h, w))
    field_ = np.zeros((d, h, w), dtype=np.float32)
    for (cx, cy, cz), r, a in (((-0.25, -0.1, -0.1), 0.45, 1.0), ((0.3, 0.2, 0.1), 0.35, 0.8),
                               ((0.0, 0.3, -0.35), 0.3, 0.6)):
        field_ += a * np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / (2 * r * r))
    field_ /= field_.max()
    return Volume(field_, window=(0.0, 1.0), name=f"blobs{w}x{h}x{d}", metadata={"format": "synthetic"})


def width_tf(width: float, alpha: float = PEAK_ALPHA) -> TransferFunction:
    """One triangular peak at s = 0.5 of half-width ``width``, nothing elsewhere."""
    return TransferFunction([ControlPoint(0.0, PEAK_COLOR, 0.0), *peak(0.5, width, PEAK_COLOR, alpha),
                             ControlPoint(1.0, PEAK_COLOR, 0.0)], name=f"peak w={width:.4g} a={alpha:g}")


def extinction_tf(alpha: float) -> TransferFunction:
    """A plateau of opacity ``alpha`` per unit over s in [0.3, 0.7] whose colour alternates
    red / blue every 0.05: with colour varying inside a segment, attenuation inside it matters
    (with one colour, preint-approx would be exact whatever the extinction)."""
    stripes = [ControlPoint(0.3 + 0.05 * i, RED if i % 2 == 0 else BLUE, alpha) for i in range(9)]
    return TransferFunction([ControlPoint(0.0, RED, 0.0), ControlPoint(0.25, RED, 0.0), *stripes,
                             ControlPoint(0.75, RED, 0.0), ControlPoint(1.0, RED, 0.0)],
                            name=f"striped plateau a={alpha:g}")
