"""Image error and the small curve analyses the report is built on."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def rmse(image: np.ndarray, reference: np.ndarray, channels: slice = slice(None)) -> float:
    """Root mean square error over the pixels and the chosen channels of premultiplied RGBA."""
    a = np.asarray(image, dtype=np.float64)[..., channels]
    b = np.asarray(reference, dtype=np.float64)[..., channels]
    if a.shape != b.shape:
        raise ValueError(f"image {a.shape} and reference {b.shape} differ in shape")
    return float(np.sqrt(np.mean((a - b) ** 2)))


def psnr(error_rmse: float, peak: float = 1.0) -> float:
    """PSNR in dB of an RMSE on a [0, peak] signal (inf for a perfect match)."""
    return math.inf if error_rmse <= 0 else 20.0 * math.log10(peak / error_rmse)


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points that no other point beats in both cost (x) and error (y), ordered
    by cost: the configurations worth running."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def samples_to_reach(samples: Sequence[float], errors: Sequence[float], target: float) -> float | None:
    """The fewest samples at which the error falls to ``target`` and stays there for every
    larger count measured, interpolated log-log between the bracketing measurements. None if
    the last measurement is still above target."""
    pairs = sorted(zip(samples, errors, strict=True))
    if not pairs or pairs[-1][1] > target:
        return None
    k = len(pairs) - 1
    while k > 0 and pairs[k - 1][1] <= target:
        k -= 1
    if k == 0:
        return float(pairs[0][0])  # already below target at the smallest count: an upper bound
    (s0, e0), (s1, e1) = pairs[k - 1], pairs[k]
    if e1 <= 0 or e0 <= e1:
        return float(s1)
    f = (math.log(e0) - math.log(target)) / (math.log(e0) - math.log(e1))
    return float(math.exp(math.log(s0) + f * (math.log(s1) - math.log(s0))))
