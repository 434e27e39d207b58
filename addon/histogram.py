"""The volume's histogram under its Color Ramp: one line of bar glyphs across the value window
(the ramp's s from 0 to 1), log scaled, so where the data lies shows against the ramp's stops.
The counts are core.histogram.window_counts'; the line is cached per volume and window.
"""

from __future__ import annotations

import math

from ..core import Volume
from ..core.histogram import window_counts

BARS = 48  # bins across the window: about the ramp's width in a panel at its usual size
GLYPHS = " \u2581\u2582\u2583\u2584\u2585\u2586\u2587\u2588"  # empty, then 1/8 .. 8/8 high
MAX_CACHED = 32

_cache: dict[tuple, str] = {}


def bars(counts) -> str:
    """One glyph a bin, its height log(1 + count) over the fullest bin's (a bin with any voxel
    shows at least the lowest bar)."""
    top = math.log1p(max(max(counts, default=0), 1))
    levels = len(GLYPHS) - 1
    return "".join(GLYPHS[0] if c <= 0 else GLYPHS[max(1, round(levels * math.log1p(c) / top))] for c in counts)


def line(volume: Volume, window: tuple[float, float], width: int = BARS) -> str:
    """The bar line of ``volume``'s values over ``window`` (data units), cached per volume
    (and its version: data edited in place) and window."""
    key = (id(volume), volume.version, tuple(float(v) for v in window), width)
    if key not in _cache:
        if len(_cache) >= MAX_CACHED:
            _cache.clear()
        _cache[key] = bars(window_counts(volume, window, width).tolist())
    return _cache[key]


def clear() -> None:
    _cache.clear()
