"""Transfer functions: piecewise-linear (s, RGB, alpha) points, sampled into float tables.

alpha is the opacity over the reference length ``unit`` (box units), so an image does not
change with the sample count: extinction tau(s) = -ln(1 - alpha(s)) / unit, emission L(s) = RGB.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from .errors import SettingsError
from .jsonfile import load_json

MIN_TABLE_SIZE = 2
MAX_TABLE_SIZE = 4096
# the table size for a TF whose features are all wide enough for it (what every image was made with)
DEFAULT_TABLE_SIZE = 256
# a feature (the s-interval between two control points that differ) spans at least this many
# table intervals in a table sized for the TF: a triangular peak then keeps >= 7/8 of its height
ENTRIES_PER_FEATURE = 4
# colours are emission (may exceed 1, HDR ramps); beyond this the float32 tables overflow to NaN
MAX_COLOR = 1e4
# the opacity reference length, box units: far below a voxel of the largest volume, far above the box
MIN_UNIT, MAX_UNIT = 1e-6, 1e6
# the largest magnitude of a value window's ends: the shaders map values to s in float32, whose
# range ends at 3.4e38 (a window of +-1e38 already renders blank); data beyond needs rescaling
MAX_WINDOW = 1e30
# alpha = 1 would mean infinite extinction; this caps tau at ln(1e6) per unit.
MAX_ALPHA = 1.0 - 1e-6


@dataclass(frozen=True)
class ControlPoint:
    s: float
    color: tuple[float, float, float]
    alpha: float


@dataclass(frozen=True, init=False)
class TransferFunction:
    """Piecewise-linear in RGB and alpha between control points, clamped at the ends.

    Immutable and hashable: caches key GPU tables on :attr:`key`, which is computed once.
    ``name`` only labels messages; two functions with equal points and unit are equal.
    """

    points: tuple[ControlPoint, ...]
    unit: float | None
    name: str = field(compare=False)

    def __init__(self, points: Iterable[ControlPoint] | Iterable[dict], unit: float | None = None,
                 name: str = "transfer function") -> None:
        pts = [_normalised(p, name) if isinstance(p, ControlPoint) else _point_from_dict(p, name)
               for p in points]
        if not pts:
            raise SettingsError(f"{name}: a transfer function needs at least one point")
        for index, p in enumerate(pts):
            if not (0.0 <= p.s <= 1.0) or not (0.0 <= p.alpha <= 1.0):
                raise SettingsError(f"{name}: point {index} (s={p.s}, alpha={p.alpha}): s and alpha "
                                    "must lie in [0, 1]")
            if len(p.color) != 3 or not all(0.0 <= c <= MAX_COLOR for c in p.color):
                raise SettingsError(f"{name}: point {index} (s={p.s}): color must be three numbers in "
                                    f"[0, {MAX_COLOR:g}], got {list(p.color)}")
        if unit is not None and not (isinstance(unit, (int, float, np.number)) and MIN_UNIT <= unit <= MAX_UNIT):
            raise SettingsError(f"{name}: unit must be a length in [{MIN_UNIT:g}, {MAX_UNIT:g}] box units, "
                                f"got {unit!r}")
        object.__setattr__(self, "points", tuple(sorted(pts, key=lambda p: p.s)))
        object.__setattr__(self, "unit", None if unit is None else float(unit))
        object.__setattr__(self, "name", name)

    @cached_property
    def key(self) -> tuple:
        """What the function's tables depend on, as a hashable value (computed once)."""
        return (tuple((p.s, *p.color, p.alpha) for p in self.points), self.unit)

    def __hash__(self) -> int:
        return hash(self.key)

    def replace(self, **changes: Any) -> TransferFunction:
        """A copy with ``points``, ``unit`` or ``name`` changed."""
        fields = {"points": self.points, "unit": self.unit, "name": self.name, **changes}
        return TransferFunction(fields["points"], unit=fields["unit"], name=fields["name"])

    # -- evaluation ------------------------------------------------------------------------
    def rgba(self, s: np.ndarray) -> np.ndarray:
        """Colour and alpha (per unit) at s, float64, shape s.shape + (4,)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
        xs = np.array([p.s for p in self.points])
        cols = np.array([(*p.color, p.alpha) for p in self.points], dtype=np.float64)
        return np.stack([np.interp(s, xs, cols[:, c]) for c in range(4)], axis=-1)

    def emission_extinction(self, s: np.ndarray, unit: float) -> np.ndarray:
        """L (RGB) and tau (per box unit) at s, float64, shape s.shape + (4,)."""
        out = self.rgba(s)
        out[..., 3] = -np.log1p(-np.minimum(out[..., 3], MAX_ALPHA)) / unit
        return out

    def table(self, size: int, unit: float) -> np.ndarray:
        """(size, 4) float32: L and tau sampled at s_i = i / (size - 1), the table the GPU
        filters linearly (texel centres hit the nodes exactly)."""
        check_table_size(size)
        return self.emission_extinction(np.linspace(0.0, 1.0, size), unit).astype(np.float32)

    def resolve_unit(self, default_unit: float) -> float:
        return self.unit if self.unit is not None else default_unit

    def narrowest_feature(self) -> tuple[float, float] | None:
        """(width, s) of the narrowest interval between neighbouring control points over which
        the function changes visibly (alpha, or colour where alpha is not zero), or None for a
        function without one. Steps (two points at one s) and flat stretches are no features."""
        narrowest = None
        for a, b in itertools.pairwise(self.points):
            width = b.s - a.s
            changes = a.alpha != b.alpha or (a.color != b.color and max(a.alpha, b.alpha) > 0.0)
            if width > 0.0 and changes and (narrowest is None or width < narrowest[0]):
                narrowest = (width, a.s)
        return narrowest

    def needed_table_size(self) -> int:
        """Table entries for which the narrowest feature spans ENTRIES_PER_FEATURE intervals,
        at least DEFAULT_TABLE_SIZE; may exceed MAX_TABLE_SIZE (the caller caps and warns)."""
        feature = self.narrowest_feature()
        if feature is None:
            return DEFAULT_TABLE_SIZE
        return max(DEFAULT_TABLE_SIZE, math.ceil(ENTRIES_PER_FEATURE / feature[0]) + 1)

    # -- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d: dict = {"points": [{"s": p.s, "color": list(p.color), "alpha": p.alpha} for p in self.points]}
        if self.unit is not None:
            d["unit"] = self.unit
        return d

    @classmethod
    def from_dict(cls, d: object, name: str = "transfer function") -> TransferFunction:
        if not isinstance(d, dict) or not isinstance(d.get("points"), list):
            raise SettingsError(f"{name}: expected {{\"points\": [{{\"s\", \"color\", \"alpha\"}}, ...]}}")
        unit = d.get("unit")
        if unit is not None and (not isinstance(unit, (int, float)) or isinstance(unit, bool)):
            raise SettingsError(f"{name}: unit must be a number")
        return cls(d["points"], unit=unit, name=name)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TransferFunction:
        return cls.from_dict(load_json(path, "transfer function"), name=str(path))

    def __repr__(self) -> str:
        return f"TransferFunction({self.to_dict()!r})"


def _normalised(point: ControlPoint, name: str) -> ControlPoint:
    """The point with plain float fields and a colour tuple, so that it hashes."""
    try:
        return ControlPoint(float(point.s), tuple(float(c) for c in point.color), float(point.alpha))
    except (TypeError, ValueError):
        raise SettingsError(f"{name}: each point needs numeric s, color [r, g, b] and alpha; got {point!r}") from None


def _point_from_dict(d: object, name: str) -> ControlPoint:
    try:
        color = tuple(float(c) for c in d["color"])  # type: ignore[index]
        return ControlPoint(float(d["s"]), color, float(d["alpha"]))  # type: ignore[index]
    except (TypeError, KeyError, ValueError):
        raise SettingsError(f"{name}: each point needs numeric s, color [r, g, b] and alpha; got {d!r}") from None


def check_table_size(size: int) -> None:
    if (not isinstance(size, (int, np.integer)) or isinstance(size, bool)
            or not (MIN_TABLE_SIZE <= size <= MAX_TABLE_SIZE)):
        raise SettingsError(f"table_size must be an integer in {MIN_TABLE_SIZE}..{MAX_TABLE_SIZE}, got {size!r}")


def peak(center: float, width: float, color: tuple[float, float, float], alpha: float) -> list[ControlPoint]:
    """A triangular opacity peak: the sharp transfer function slab artefacts come from."""
    return [ControlPoint(max(center - width, 0.0), color, 0.0), ControlPoint(center, color, alpha),
            ControlPoint(min(center + width, 1.0), color, 0.0)]


def default_transfer_function() -> TransferFunction:
    """A haze plus a sharp bright shell: shows both smooth and sharp classification."""
    return TransferFunction([
        ControlPoint(0.0, (0.0, 0.0, 0.0), 0.0),
        ControlPoint(0.30, (0.10, 0.25, 0.80), 0.0),
        ControlPoint(0.40, (0.20, 0.45, 0.95), 0.03),
        ControlPoint(0.52, (0.30, 0.60, 1.00), 0.03),
        ControlPoint(0.56, (1.00, 0.75, 0.30), 0.90),
        ControlPoint(0.60, (1.00, 0.45, 0.15), 0.0),
        ControlPoint(1.0, (1.00, 0.45, 0.15), 0.0),
    ], name="default")
