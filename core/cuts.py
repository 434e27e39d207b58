"""Cuts: what of a volume a frame keeps, in box space (the cameras' space: the volume fills
[0, extent], its longest side 1).

Three kinds, in any combination:
- a clip plane (:class:`ClipPlane`) keeps the side its normal points to; two facing planes keep
  a slab between them;
- a crop box (:class:`CutBox` in ``Cuts.crops``) keeps its inside;
- a cutaway box (:class:`CutBox` in ``Cuts.cutaways``) removes its inside.

Every cut is made of half-spaces, so a ray's kept part is found exactly: the planes and crop
boxes together keep one convex region (one interval of the ray), and each cutaway removes one
interval from it, so that a ray keeps at most ``MAX_INTERVALS`` separate intervals
(:meth:`Cuts.intervals`). A box is a parallelepiped, ``center + axes @ u`` for u in [-1, 1]^3,
so that any affine image of a cube (a Blender Empty under the volume's transform) is one box;
``CutBox.from_corners`` and ``from_fractions`` make the axis-aligned ones of the CLI.

``cap`` (CAPS) says what a cut's face shows where a ray enters the kept material through it:
nothing ("none": the cut is hollow), the data on the face through the transfer function, opaque
("tf"), or the value window as an opaque grey slice ("grey").

The core takes cuts as values (``core.request.make_request(..., cuts=Cuts(...))``); the
Blender add-on makes them from cutter objects, the CLI from --crop, --clip-plane, --cutaway.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import SettingsError

MAX_CLIP_PLANES = 6
MAX_CROPS = 2
MAX_CUTAWAYS = 2
# one interval the planes and crops keep, split once by each cutaway
MAX_INTERVALS = MAX_CUTAWAYS + 1
CAPS = ("none", "tf", "grey")
# a box whose axes span less volume than this (box units cubed) is flat: no inside to keep
MIN_BOX_VOLUME = 1e-12
# coordinates beyond this (box units) are no cut but a mistake (the box is at most 1 long)
MAX_COORDINATE = 1e6
# a kept interval that starts this close (box units) to where the ray enters the volume starts
# on the volume's own face or the near plane, which no cut made: no cap, no cut-face shading
FACE_MARGIN = 1e-5
# the cap index of an interval that starts on no cut face
NO_FACE = -1
# lit modes light this many (finest) voxels behind a cut face by the face's normal, not by the
# data's gradient (settings' cut_shading)
CUT_SHADING_VOXELS = 1.0
# the gradient magnitude (s per box unit) a cut face's normal is lit as: far past any shading
# fade, so the face is lit in full
FACE_GRADIENT = 1e6


def glsl_defines(cuts: Cuts) -> tuple[str, ...]:
    """The #defines of addon/shaders/cuts.glsl for ``cuts``: the CUTS variant, the limits it is
    sized by, and CUTAWAYS / CUT_CAPS where they are used (a frame of planes and crops alone
    marches one interval a ray, as an uncut one)."""
    defines = ["CUTS", f"MAX_INTERVALS {MAX_INTERVALS}", f"MAX_CLIP_PLANES {MAX_CLIP_PLANES}",
               f"MAX_CROPS {MAX_CROPS}",
               f"MAX_CUTAWAYS {MAX_CUTAWAYS}", f"FACE_MARGIN {FACE_MARGIN:.1e}", f"NO_FACE {NO_FACE}",
               f"CAP_TF {CAPS.index('tf')}", f"CAP_GREY {CAPS.index('grey')}", f"FACE_GRADIENT {FACE_GRADIENT:.1e}"]
    if cuts.cutaways:
        defines.append("CUTAWAYS")
    if any(cut.cap != "none" for cut in (*cuts.planes, *cuts.crops, *cuts.cutaways)):
        defines.append("CUT_CAPS")
    return tuple(defines)

Vector3 = tuple[float, float, float]


def _vector(value: object, what: str) -> Vector3:
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SettingsError(f"{what} must be 3 numbers, got {value!r}") from None
    if array.size != 3:
        raise SettingsError(f"{what} must be 3 numbers, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise SettingsError(f"{what} must be finite, got {tuple(array.tolist())}")
    if np.any(np.abs(array) > MAX_COORDINATE):
        raise SettingsError(f"{what} lies beyond {MAX_COORDINATE:g} box units: {tuple(array.tolist())}")
    return (float(array[0]), float(array[1]), float(array[2]))


def _cap(cap: object, what: str) -> str:
    if cap not in CAPS:
        raise SettingsError(f"{what} cap must be one of {', '.join(CAPS)}; got {cap!r}")
    return str(cap)


@dataclass(frozen=True)
class ClipPlane:
    """Keeps the points p with normal . (p - point) >= 0; the normal is made unit length."""

    point: Vector3
    normal: Vector3
    cap: str = "none"

    def __post_init__(self) -> None:
        point = _vector(self.point, "clip plane point")
        normal = np.array(_vector(self.normal, "clip plane normal"))
        length = float(np.linalg.norm(normal))
        if not length > 0.0:
            raise SettingsError("clip plane normal must not be zero")
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "normal", tuple(float(v) for v in normal / length))
        object.__setattr__(self, "cap", _cap(self.cap, "clip plane"))

    @property
    def offset(self) -> float:
        """normal . point: the plane keeps normal . p >= offset."""
        return float(np.dot(self.normal, self.point))


@dataclass(frozen=True)
class CutBox:
    """The parallelepiped center + axes @ u, u in [-1, 1]^3; ``axes`` are its three half-edge
    vectors (the columns of a 3x3 matrix), in box space."""

    center: Vector3
    axes: tuple[Vector3, Vector3, Vector3]
    cap: str = "none"

    def __post_init__(self) -> None:
        center = _vector(self.center, "box centre")
        try:
            axes = tuple(_vector(a, f"box axis {i + 1}") for i, a in enumerate(self.axes))
        except TypeError:
            raise SettingsError(f"box axes must be three vectors, got {self.axes!r}") from None
        if len(axes) != 3:
            raise SettingsError(f"box axes must be three vectors, got {len(axes)}")
        if not abs(np.linalg.det(np.array(axes).T)) * 8.0 > MIN_BOX_VOLUME:
            raise SettingsError("box is flat (its axes span no volume)")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "cap", _cap(self.cap, "box"))

    @classmethod
    def from_corners(cls, lo: Sequence[float], hi: Sequence[float], cap: str = "none") -> CutBox:
        """The axis-aligned box between corners lo and hi (box units); lo < hi on every axis."""
        lo_v, hi_v = np.array(_vector(lo, "box corner")), np.array(_vector(hi, "box corner"))
        if not np.all(lo_v < hi_v):
            raise SettingsError(f"box corners must increase on every axis: {tuple(lo_v.tolist())} "
                                f"to {tuple(hi_v.tolist())}")
        half = (hi_v - lo_v) / 2.0
        return cls(tuple((lo_v + half).tolist()), tuple(tuple(row) for row in np.diag(half).tolist()), cap)

    @classmethod
    def from_fractions(cls, lo: Sequence[float], hi: Sequence[float], extent: Sequence[float],
                       cap: str = "none") -> CutBox:
        """The axis-aligned box between corners given as fractions 0..1 of each axis of a
        volume whose box is [0, extent] (the CLI's --crop and --cutaway)."""
        lo_f, hi_f = np.array(_vector(lo, "box corner")), np.array(_vector(hi, "box corner"))
        if np.any(lo_f < 0.0) or np.any(hi_f > 1.0):
            raise SettingsError(f"box corners must be fractions 0..1 of each axis: {tuple(lo_f.tolist())} "
                                f"to {tuple(hi_f.tolist())}")
        extent_v = np.asarray(extent, dtype=np.float64)
        return cls.from_corners(lo_f * extent_v, hi_f * extent_v, cap)

    @property
    def slabs(self) -> tuple[np.ndarray, np.ndarray]:
        """(normals, centres): the box is |normals[i] . p - centres[i]| <= 1 for i = 0..2 (the
        rows of the inverse of the axes' matrix, and each row . center)."""
        normals = np.linalg.inv(np.array(self.axes, dtype=np.float64).T)
        return normals, normals @ np.array(self.center)


@dataclass(frozen=True)
class Cuts:
    """The cuts of one volume in one frame; ``Cuts()`` cuts nothing."""

    planes: tuple[ClipPlane, ...] = field(default=())
    crops: tuple[CutBox, ...] = field(default=())
    cutaways: tuple[CutBox, ...] = field(default=())

    def __post_init__(self) -> None:
        for name, kind, limit in (("planes", ClipPlane, MAX_CLIP_PLANES), ("crops", CutBox, MAX_CROPS),
                                  ("cutaways", CutBox, MAX_CUTAWAYS)):
            items = tuple(getattr(self, name))
            if len(items) > limit:
                raise SettingsError(f"at most {limit} {name.rstrip('s')} cuts per volume, got {len(items)}")
            for item in items:
                if not isinstance(item, kind):
                    raise SettingsError(f"{name} must hold core.cuts.{kind.__name__} values, "
                                        f"got {type(item).__name__}")
            object.__setattr__(self, name, items)

    def __bool__(self) -> bool:
        return bool(self.planes or self.crops or self.cutaways)

    def within(self, extent: Sequence[float]) -> Cuts:
        """These cuts less those that remove nothing of the volume's box [0, extent]: a plane or
        crop box that keeps all of it, a cutaway beside it. What the ray caster compiles and
        binds, so that such cuts (a crop of the whole box) cost nothing."""
        corners = np.array(list(itertools.product(*[(0.0, float(e)) for e in extent])))

        def keeps_all(faces) -> bool:
            return all(np.all(corners @ np.array(normal) >= offset) for normal, offset, _ in faces)

        planes = tuple(plane for plane in self.planes if not keeps_all(Cuts(planes=(plane,)).keep_faces))
        crops = tuple(box for box in self.crops if not keeps_all(Cuts(crops=(box,)).keep_faces))
        cutaways = tuple(box for box in self.cutaways if _meets_box(box, corners.max(axis=0)))
        return Cuts(planes, crops, cutaways)

    @property
    def keep_faces(self) -> tuple[tuple[Vector3, float, str], ...]:
        """The half-spaces the planes and crop boxes keep, each (unit normal n, offset w, cap):
        the points with n . p >= w; a crop box gives its six faces, in slab order."""
        faces = [(plane.normal, plane.offset, plane.cap) for plane in self.planes]
        for box in self.crops:
            normals, centres = box.slabs
            for normal, centre in zip(normals, centres, strict=True):
                length = float(np.linalg.norm(normal))
                for sign, offset in ((1.0, centre - 1.0), (-1.0, -(centre + 1.0))):
                    faces.append((tuple((sign * normal / length).tolist()), float(offset / length), box.cap))
        return tuple(faces)

    def intervals(self, origin: np.ndarray, direction: np.ndarray, t0: np.ndarray,
                  t1: np.ndarray) -> np.ndarray:
        """The kept intervals of rays origin + t direction over [t0, t1] (arrays (..., 3), (..., 3),
        (...), (...)): shape (..., MAX_INTERVALS, 2), in ray order, an unused or empty interval
        has its start at or past its end. Exact: each cut's face is where the ray meets it."""
        return self.kept(origin, direction, t0, t1).spans

    def kept(self, origin: np.ndarray, direction: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> KeptIntervals:
        """:meth:`intervals` with the cut face each interval starts on (addon/shaders/cuts.glsl
        computes the same in the same order): a start farther than FACE_MARGIN past t0 that a
        cut made is that cut's face; t0 itself (the volume's own face, the near plane) is none."""
        origin = np.asarray(origin, dtype=np.float64)
        direction = np.asarray(direction, dtype=np.float64)
        t0 = np.asarray(t0, dtype=np.float64)
        start = np.array(t0, copy=True)
        end = np.array(t1, dtype=np.float64, copy=True)
        normal = np.zeros(start.shape + (3,))
        cap = np.full(start.shape, NO_FACE, dtype=np.int64)
        for face_normal, offset, face_cap in self.keep_faces:
            enter, leave = _half_space(origin, direction, np.array(face_normal), offset)
            later = enter > start
            start = np.where(later, enter, start)
            normal = np.where(later[..., None], -np.array(face_normal), normal)
            cap = np.where(later, CAPS.index(face_cap), cap)
            end = np.minimum(end, leave)
        kept = [(start, end, normal, cap)]
        for box in self.cutaways:
            c0, c1, exit_normal = _box_exit(origin, direction, box)
            hit = c0 < c1
            split = []
            for a, b, face, face_cap in kept:
                split.append((a, np.where(hit, np.minimum(b, c0), b), face, face_cap))
                behind = hit & (c1 > a)  # the part behind the cutaway starts on its face
                split.append((np.where(hit, np.maximum(a, c1), b), b,
                              np.where(behind[..., None], -exit_normal, face),
                              np.where(behind, CAPS.index(box.cap), face_cap)))
            kept = split
        spans = np.stack([np.stack(piece[:2], axis=-1) for piece in kept], axis=-2)
        normals = np.stack([piece[2] for piece in kept], axis=-2)
        caps = np.stack([piece[3] for piece in kept], axis=-1)
        on_face = spans[..., 0] > t0[..., None] + FACE_MARGIN
        caps = np.where(on_face, caps, NO_FACE)
        normals = np.where(on_face[..., None], normals, 0.0)
        return _compact(KeptIntervals(spans, normals, caps))


@dataclass(frozen=True)
class KeptIntervals:
    """What :meth:`Cuts.kept` finds for rays (...): spans (..., MAX_INTERVALS, 2) as
    :meth:`Cuts.intervals`; for each interval the cut face it starts on, face_caps (...,
    MAX_INTERVALS) the index of its cap in CAPS (NO_FACE: it starts on no cut face) and
    face_normals (..., MAX_INTERVALS, 3) the face's unit normal, facing the ray's origin (out
    of the kept material; zero where there is no face)."""

    spans: np.ndarray
    face_normals: np.ndarray
    face_caps: np.ndarray

    @property
    def empty(self) -> np.ndarray:
        """Where an interval keeps nothing (..., MAX_INTERVALS)."""
        return self.spans[..., 0] >= self.spans[..., 1]


def _half_space(origin: np.ndarray, direction: np.ndarray, normal: np.ndarray, offset: float):
    """The t range where n . (o + t d) >= offset (the whole line or nothing when n . d = 0)."""
    height = origin @ normal - offset  # n . o - offset: >= 0 where the origin is kept
    rate = direction @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = -height / rate
    inf = np.full_like(height, math.inf)
    enter = np.where(rate > 0, crossing, np.where(rate < 0, -inf, np.where(height >= 0, -inf, inf)))
    leave = np.where(rate < 0, crossing, np.where(rate > 0, inf, np.where(height >= 0, inf, -inf)))
    return enter, leave


def _meets_box(box: CutBox, extent: np.ndarray) -> bool:
    """Whether ``box`` may overlap [0, extent] (its corners' bounds do: conservative)."""
    corners = np.array(box.center) + np.array(list(itertools.product((-1.0, 1.0), repeat=3))) @ np.array(box.axes)
    return bool(np.all(corners.min(axis=0) < extent) and np.all(corners.max(axis=0) > 0.0))


def _box_exit(origin: np.ndarray, direction: np.ndarray, box: CutBox):
    """The t range inside ``box`` (empty where enter >= leave) and the unit outward normal of
    the face the ray leaves it by."""
    normals, centres = box.slabs
    enter = np.full(origin.shape[:-1], -math.inf)
    leave = np.full(origin.shape[:-1], math.inf)
    exit_normal = np.zeros(origin.shape)
    for normal, centre in zip(normals, centres, strict=True):
        unit = normal / np.linalg.norm(normal)
        for offset, sign in ((centre - 1.0, 1.0), (-(centre + 1.0), -1.0)):
            a, b = _half_space(origin, direction, sign * normal, offset)
            sooner = b < leave
            exit_normal = np.where(sooner[..., None], -sign * unit, exit_normal)
            enter, leave = np.maximum(enter, a), np.minimum(leave, b)
    return enter, leave, exit_normal


def _compact(kept: KeptIntervals) -> KeptIntervals:
    """``kept`` (k intervals a ray, k <= 2^MAX_CUTAWAYS; at most MAX_INTERVALS of them are
    non-empty) with the empty ones moved last, padded or trimmed to MAX_INTERVALS, in ray order."""
    missing = MAX_INTERVALS - kept.spans.shape[-2]
    if missing > 0:  # fewer cutaways than the most: pad with empty intervals
        pad = [(0, 0)] * (kept.spans.ndim - 2)
        kept = KeptIntervals(np.pad(kept.spans, [*pad, (0, missing), (0, 0)]),
                             np.pad(kept.face_normals, [*pad, (0, missing), (0, 0)]),
                             np.pad(kept.face_caps, [*pad, (0, missing)], constant_values=NO_FACE))
    empty = kept.empty
    key = np.where(empty, math.inf, kept.spans[..., 0])
    order = np.argsort(key, axis=-1, kind="stable")[..., :MAX_INTERVALS]
    gone = np.take_along_axis(empty, order, axis=-1)
    spans = np.where(gone[..., None], 0.0, np.take_along_axis(kept.spans, order[..., None], axis=-2))
    normals = np.where(gone[..., None], 0.0, np.take_along_axis(kept.face_normals, order[..., None], axis=-2))
    caps = np.where(gone, NO_FACE, np.take_along_axis(kept.face_caps, order, axis=-1))
    return KeptIntervals(spans, normals, caps)
