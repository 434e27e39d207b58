"""Bricked multi-resolution volumes, host side: a pyramid of levels cut into bricks, read lazily,
and the per-frame choice of which bricks the GPU should hold.

A :class:`Pyramid` holds levels 0 (full resolution) .. N-1, each an array-like (numpy, a
memory map, a zarr array: anything that slices to numpy) of (z, y, x) voxels. Level L voxel k
spans level-0 voxel edges [offset_L + factor_L k, offset_L + factor_L (k + 1)] per axis, the
factors powers of two: for a pyramid built here (2 x 2 x 2 box filter, core/gpu/lod.py) the
offset is 0; an OME-Zarr store's scale and translation give its own. Each level is cut into
bricks of BRICK_VOXELS^3 voxels; a brick is read with a one-voxel apron (clamped to the edge),
so trilinear filtering inside a brick of the GPU pool reads the same values as in one texture.

Per frame :func:`plan_frame` refines, level by level from the coarsest down, the bricks whose
voxels are larger on screen than a pixel (or the sampling step) at their nearest point, those
largest on screen first, skipping bricks outside the view and bricks the transfer function
leaves empty (their value ranges, as core.occupancy makes them, where known), until the pool is
full: then the rest stay coarser and the plan says so. Every level-0 cell of the page table
points at the finest chosen brick covering it (core/gpu/bricks.py); the coarsest level is always
chosen whole, so no point is ever without data.

Pyramids of arrays are built by core.gpu.lod.build_pyramid: lazily for a memory-mapped file (a
coarse brick is built from the finer levels when first read), where :meth:`Pyramid.preview` gives
an unbuilt brick at once from the data's voxels and :meth:`Pyramid.is_cheap` says which bricks a
progressive frame may build.
"""

from __future__ import annotations

import os
import weakref
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .errors import SettingsError, VolumeFormatError
from .limits import check_claim, describe_bytes, memory_budget, parse_bytes
from .volume import Volume

BRICK_VOXELS = 32  # the core of a brick, per axis
SLOT_VOXELS = BRICK_VOXELS + 2  # with its one-voxel apron on each side
MAX_LEVELS = 16  # the shader's per-level uniform arrays (32 * 2^15 voxels a side)
HOST_BUDGET_ENV = "VOLRAY_HOST_BUDGET"
# a pyramid's Volume holds its finest level of at most this many bytes (volume_of)
OVERVIEW_BYTES = 16 << 20
# of the host memory budget (core/limits.py) the brick cache may hold where nothing says otherwise
HOST_CACHE_FRACTION = 0.25

_host_budget: int | None = None
# id(voxels) -> (a weak reference to them, their pyramid): volumes sharing voxels share it
# (dataclasses.replace of a volume, a window override, keeps its pyramid)
_pyramids: dict[int, tuple[weakref.ref, Pyramid]] = {}


def host_budget() -> int:
    """Bytes of bricks the host cache of each pyramid may hold."""
    if _host_budget is not None:
        return _host_budget
    if os.environ.get(HOST_BUDGET_ENV):
        return parse_bytes(os.environ[HOST_BUDGET_ENV], HOST_BUDGET_ENV)
    return int(memory_budget() * HOST_CACHE_FRACTION)


def set_host_budget(nbytes: int | None) -> None:
    """Overrides host_budget() for this process (None: back to the environment or the default)."""
    global _host_budget
    if nbytes is not None and not (isinstance(nbytes, int) and nbytes > 0):
        raise SettingsError(f"host budget must be a positive number of bytes, got {nbytes!r}")
    _host_budget = nbytes


def attach(volume, pyramid: Pyramid) -> None:
    """Renders ``volume`` (and every volume of the same voxels) through ``pyramid``'s bricks:
    the ray caster asks :func:`pyramid_of`."""
    for key, (ref, _) in list(_pyramids.items()):
        if ref() is None:
            del _pyramids[key]
    _pyramids[id(volume.data)] = (weakref.ref(volume.data), pyramid)


def detach(volume) -> None:
    """Renders ``volume`` (and every volume of the same voxels) through one texture again."""
    _pyramids.pop(id(volume.data), None)


def pyramid_of(volume) -> Pyramid | None:
    entry = _pyramids.get(id(volume.data))
    return entry[1] if entry is not None and entry[0]() is volume.data else None


@dataclass
class Level:
    """One level: its voxels (z, y, x) and where they lie in level-0 voxel edges, per axis x, y, z."""

    data: object
    factor: tuple[float, float, float]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def dims(self) -> tuple[int, int, int]:
        nz, ny, nx = self.data.shape[:3]
        return nx, ny, nz

    @property
    def bricks(self) -> tuple[int, int, int]:
        """Bricks per axis (x, y, z)."""
        return tuple(-(-n // BRICK_VOXELS) for n in self.dims)

    def brick_span(self, axis: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Level-0 voxel edges [start, end) that brick ``index`` covers along ``axis`` (x, y, z)."""
        start = self.offset[axis] + self.factor[axis] * BRICK_VOXELS * index
        end = self.offset[axis] + self.factor[axis] * np.minimum(BRICK_VOXELS * (index + 1), self.dims[axis])
        return start, end

    def cell_bricks(self, axis: int, cells: int) -> np.ndarray:
        """The brick of this level that holds each level-0 cell's centre along ``axis`` (the
        shader computes the same: bricks.glsl)."""
        centre = (np.arange(cells) + 0.5) * BRICK_VOXELS
        index = np.floor((centre - self.offset[axis]) / (self.factor[axis] * BRICK_VOXELS)).astype(np.int64)
        return np.clip(index, 0, self.bricks[axis] - 1)


class Pyramid:
    """Levels 0 .. N-1 of one volume, its bricks read lazily through a host cache bounded by
    host_budget(), with the value ranges of the bricks read so far (or all, where known)."""

    def __init__(self, levels: Sequence[Level], name: str = "volume",
                 ranges: dict[int, tuple[np.ndarray, np.ndarray]] | None = None,
                 fine_ranges: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        if not levels or len(levels) > MAX_LEVELS:
            raise VolumeFormatError(name, f"a pyramid has 1 to {MAX_LEVELS} levels, got {len(levels)}")
        self.levels = list(levels)
        self.name = name
        self.dtype = np.dtype(levels[0].data.dtype).newbyteorder("=")
        if self.dtype not in (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)):
            raise VolumeFormatError(name, f"bricked volumes hold uint8, uint16 or float32, not {self.dtype}")
        for level in self.levels:
            for f in level.factor:
                if not (f >= 1 and float(np.log2(f)).is_integer()):
                    raise VolumeFormatError(name, f"pyramid levels must shrink by powers of two, got factor {f:g}")
        # (lo, hi) per level, arrays (z, y, x) of bricks, NaN where not yet known
        self.ranges = ranges if ranges is not None else {}
        for index, level in enumerate(self.levels):
            if index not in self.ranges:
                shape = level.bricks[::-1]
                self.ranges[index] = (np.full(shape, np.nan), np.full(shape, np.nan))
        # level 0's ranges per core.occupancy.BRICK^3, where known (a pyramid built here): the
        # ray caster's empty-space skipping at the single texture's grain
        self.fine_ranges = fine_ranges
        self.cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self.cache_bytes = 0
        self.bytes_read = 0
        self.bricks_read = 0
        self.previews_read = 0  # bricks given as previews (see preview)

    @property
    def dims(self) -> tuple[int, int, int]:
        return self.levels[0].dims

    @property
    def cells(self) -> tuple[int, int, int]:
        """The page table's cells per axis (x, y, z): level 0's bricks."""
        return self.levels[0].bricks

    @property
    def slot_bytes(self) -> int:
        return SLOT_VOXELS ** 3 * self.dtype.itemsize

    def _region(self, level: int, index: tuple[int, int, int]) -> tuple[tuple[slice, ...], list]:
        """The slices (z, y, x) of brick ``index`` with its apron inside the level, and the
        edge padding that completes it to SLOT_VOXELS a side."""
        source = self.levels[level]
        lows, pads = [], []
        for axis in (2, 1, 0):  # z, y, x
            n = source.dims[axis]
            start = index[axis] * BRICK_VOXELS - 1
            end = start + SLOT_VOXELS
            lo, hi = max(start, 0), min(end, n)
            lows.append(slice(lo, hi))
            pads.append((lo - start, end - hi))
        return tuple(lows), pads

    def is_built(self, level: int, index: tuple[int, int, int]) -> bool:
        """Whether reading the brick costs no more than its own voxels (a lazily built level,
        core.gpu.lod.LazyLevel, builds the rest from the finer levels first)."""
        check = getattr(self.levels[level].data, "is_built", None)
        return check is None or (level, index) in self.cache or bool(check(self._region(level, index)[0]))

    def is_cheap(self, level: int, index: tuple[int, int, int]) -> bool:
        """Whether the brick is built or reads only voxels that are there (its finer level's
        region built, or the data): at most eight bricks' worth of reading."""
        if self.is_built(level, index):
            return True
        check = getattr(self.levels[level].data, "finer_built", None)
        return check is None or bool(check(self._region(level, index)[0]))

    def _padded(self, block: np.ndarray, pads: list) -> np.ndarray:
        block = np.pad(block.astype(self.dtype, copy=False), pads, mode="edge")
        if self.dtype.kind == "f" and not np.isfinite(block).all():
            block = np.nan_to_num(block, nan=0.0, posinf=np.finfo(np.float32).max, neginf=0.0)
        return block

    def preview(self, level: int, index: tuple[int, int, int]) -> np.ndarray:
        """The brick as :meth:`brick` gives it where it is built; else, without building it, the
        finest level's voxel nearest each voxel's centre (LazyLevel.preview): for a first image
        that does not wait for the pyramid. Neither cached nor counted in the value ranges."""
        source = self.levels[level].data
        if self.is_built(level, index) or not hasattr(source, "preview"):
            return self.brick(level, index)
        lows, pads = self._region(level, index)
        try:
            block = np.asarray(source.preview(lows))
        except (OSError, ValueError, KeyError) as exc:
            raise VolumeFormatError(self.name, f"reading brick {index} of level {level}: {exc}") from None
        self.previews_read += 1
        return self._padded(block, pads)

    def save(self) -> None:
        """Keeps what lazily built levels have built so far for the next run (their cache)."""
        for level in self.levels:
            save = getattr(level.data, "save", None)
            if save is not None:
                save()

    def brick(self, level: int, index: tuple[int, int, int]) -> np.ndarray:
        """The (SLOT_VOXELS,)*3 voxels (z, y, x) of brick ``index`` (x, y, z) of ``level`` with its
        apron, edge-clamped; from the host cache, else read (and its value range noted)."""
        key = (level, index)
        cached = self.cache.get(key)
        if cached is not None:
            self.cache.move_to_end(key)
            return cached
        lows, pads = self._region(level, index)
        try:
            block = np.asarray(self.levels[level].data[lows])
        except (OSError, ValueError, KeyError) as exc:
            raise VolumeFormatError(self.name, f"reading brick {index} of level {level}: {exc}") from None
        block = self._padded(block, pads)
        lo, hi = self.ranges[level]
        x, y, z = index
        lo[z, y, x], hi[z, y, x] = float(block.min()), float(block.max())
        self.bytes_read += block.nbytes
        self.bricks_read += 1
        self.cache[key] = block
        self.cache_bytes += block.nbytes
        budget = host_budget()
        while self.cache_bytes > budget and len(self.cache) > 1:
            self.cache_bytes -= self.cache.popitem(last=False)[1].nbytes
        return block


# -- the frame's choice ---------------------------------------------------------------------
@dataclass
class FramePlan:
    """The bricks one frame needs: (level, (x, y, z)) each, coarsest first; whether the pool held
    less than the view asked for."""

    bricks: list[tuple[int, tuple[int, int, int]]]
    coarsened: bool = False
    wanted: int = 0  # bricks the view asked for (more than ``bricks`` where coarsened)

    def voxels(self, pyramid: Pyramid) -> int:
        """Voxels (bricks' cores) the frame loaded."""
        return len(self.bricks) * BRICK_VOXELS ** 3

    def levels(self) -> dict[int, int]:
        counts: dict[int, int] = {}
        for level, _ in self.bricks:
            counts[level] = counts.get(level, 0) + 1
        return counts


def volume_of(pyramid: Pyramid, spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
              metadata: dict | None = None) -> Volume:
    """A Volume for ``pyramid`` (level-0 ``spacing``), attached to it: its voxels are the finest
    level of at most OVERVIEW_BYTES (its window, single-texture and CPU renders read those),
    its box level 0's; the ray caster renders its bricks."""
    itemsize = pyramid.dtype.itemsize
    index = next((k for k, level in enumerate(pyramid.levels) if int(np.prod(level.dims)) * itemsize <= OVERVIEW_BYTES),
                 len(pyramid.levels) - 1)
    overview = pyramid.levels[index]
    check_claim(pyramid.name, int(np.prod(overview.dims)) * itemsize, "the overview level")
    try:
        data = np.ascontiguousarray(overview.data[(slice(None),) * 3], dtype=pyramid.dtype)
    except (OSError, ValueError, KeyError) as exc:
        raise VolumeFormatError(pyramid.name, f"reading level {index}: {exc}") from None
    box = np.array(pyramid.dims, dtype=np.float64) * np.array(spacing, dtype=np.float64)
    volume = Volume(data, tuple(float(v) for v in box / np.array(overview.dims)), name=pyramid.name,
                    metadata={**(metadata or {}), "levels": [list(level.dims) for level in pyramid.levels],
                              "full size": describe_bytes(int(np.prod(pyramid.dims)) * itemsize),
                              "overview level": index})
    attach(volume, pyramid)
    return volume


def pixel_footprint(camera: Camera, size: tuple[int, int]) -> Callable[[np.ndarray], np.ndarray]:
    """Box units one pixel spans at distance d from the eye (a function of d)."""
    width, height = size
    projection = camera.projection(width / height)
    scale = 2.0 / (abs(projection[1, 1]) * height)
    if abs(projection[3, 2]) > 0:  # perspective: grows with the distance
        return lambda d: scale * d
    return lambda d: np.full_like(np.asarray(d, dtype=np.float64), scale)


def eye_position(camera: Camera) -> np.ndarray:
    return np.linalg.inv(camera.view)[:3, 3]


def plan_frame(pyramid: Pyramid, camera: Camera, size: tuple[int, int], extent: np.ndarray, step: float,
               slots: int, visible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
               full_resolution: bool = False) -> FramePlan:
    """The bricks of this frame within ``slots`` pool slots (see the module's docstring).
    visible(lo, hi) -> bool per brick: where the transfer function can show a value range."""
    extent = np.asarray(extent, dtype=np.float64)
    per_voxel = extent / np.array(pyramid.dims, dtype=np.float64)  # box units per level-0 voxel edge
    footprint = pixel_footprint(camera, size)
    eye = eye_position(camera)
    clip = camera.projection(size[0] / size[1]) @ camera.view
    coarsest = len(pyramid.levels) - 1

    def boxes(level: int, index: np.ndarray):
        """Box-space corners (lo, hi) of bricks ``index`` (n, 3: x, y, z) of ``level``."""
        lo, hi = np.empty((len(index), 3)), np.empty((len(index), 3))
        for axis in range(3):
            start, end = pyramid.levels[level].brick_span(axis, index[:, axis])
            lo[:, axis] = np.clip(start, 0, pyramid.dims[axis]) * per_voxel[axis]
            hi[:, axis] = np.clip(end, 0, pyramid.dims[axis]) * per_voxel[axis]
        return lo, hi

    def keep(level: int, index: np.ndarray) -> np.ndarray:
        """In view and not empty for the transfer function (unknown ranges count as visible)."""
        lo, hi = boxes(level, index)
        corners = np.stack([np.where(np.array([(c >> a) & 1 for a in range(3)], bool), hi, lo)
                            for c in range(8)], axis=1)  # (n, 8, 3)
        points = np.concatenate([corners, np.ones((*corners.shape[:2], 1))], axis=-1) @ clip.T
        w = points[..., 3:4]
        outside = np.zeros(len(index), bool)
        for axis in range(3):
            outside |= np.all(points[..., axis:axis + 1] > w, axis=1)[:, 0]
            outside |= np.all(points[..., axis:axis + 1] < -w, axis=1)[:, 0]
        ok = ~outside
        if visible is not None:
            rlo, rhi = pyramid.ranges[level]
            x, y, z = index.T
            known_lo, known_hi = rlo[z, y, x], rhi[z, y, x]
            known = ~np.isnan(known_lo)
            shown = np.ones(len(index), bool)
            if known.any():
                shown[known] = visible(known_lo[known], known_hi[known])
            ok &= shown
        return ok

    def priority(level: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(how many pixels a voxel of the brick spans at its nearest point, its size on screen)."""
        lo, hi = boxes(level, index)
        distance = np.linalg.norm(np.clip(eye, lo, hi) - eye, axis=1)
        pixel = np.maximum(footprint(distance), step)
        voxel = float(np.max(per_voxel * np.array(pyramid.levels[level].factor)))
        return voxel / np.maximum(pixel, 1e-12), np.max(hi - lo, axis=1) / np.maximum(pixel, 1e-12)

    top = pyramid.levels[coarsest]
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in top.bricks], indexing="ij"), axis=-1).reshape(-1, 3)
    chosen: list[tuple[int, tuple[int, int, int]]] = [(coarsest, tuple(int(v) for v in b)) for b in grid]
    # level by level, the bricks to refine (in view, not empty, voxels above a pixel), largest on
    # screen first, while their children fit the pool; the rest stay at their level
    refine = grid[keep(coarsest, grid)]
    coarsened = False
    wanted = len(chosen)
    for level in range(coarsest, 0, -1):
        if not len(refine):
            break
        ratio, screen = priority(level, refine)
        coarse = (ratio > 1.0) | full_resolution
        refine = refine[coarse][np.argsort(-screen[coarse], kind="stable")]
        children, parent = _children(pyramid, level, refine)
        kept = keep(level - 1, children)
        children, parent = children[kept], parent[kept]
        wanted += len(children)
        counts = np.bincount(parent, minlength=len(refine))
        fits = np.cumsum(counts) <= slots - len(chosen)
        if not fits.all():
            coarsened = True
            fits[np.argmin(fits):] = False  # the rest, smaller on screen, stay coarser
        children = children[fits[parent]]
        chosen.extend((level - 1, tuple(int(v) for v in c)) for c in children)
        refine = children
    if len(chosen) > slots:
        raise SettingsError(f"{pyramid.name}: the GPU brick pool of {slots} bricks cannot hold even the "
                            f"coarsest level ({len(chosen)} bricks of {describe_bytes(pyramid.slot_bytes)})")
    return FramePlan(chosen, coarsened, wanted)


def _children(pyramid: Pyramid, level: int, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bricks (n, 3) of level - 1 that overlap bricks ``parents`` (m, 3) of ``level``, and the
    row of ``parents`` each belongs to."""
    parent, child = pyramid.levels[level], pyramid.levels[level - 1]
    firsts, counts = [], []
    for axis in range(3):
        start, end = parent.brick_span(axis, parents[:, axis])
        span = child.factor[axis] * BRICK_VOXELS
        first = np.maximum(np.floor((start - child.offset[axis]) / span).astype(np.int64), 0)
        last = np.minimum(np.ceil((end - child.offset[axis]) / span).astype(np.int64) - 1, child.bricks[axis] - 1)
        firsts.append(first)
        counts.append(np.maximum(last - first + 1, 0))
    most = [int(c.max()) if len(c) else 0 for c in counts]
    out, rows = [], []
    for steps in np.ndindex(*most):
        inside = np.all([steps[a] < counts[a] for a in range(3)], axis=0)
        out.append(np.stack([firsts[a] + steps[a] for a in range(3)], axis=1)[inside])
        rows.append(np.flatnonzero(inside))
    if not out:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(out), np.concatenate(rows)


def page_table(pyramid: Pyramid, chosen: list[tuple[int, tuple[int, int, int]]], entries: np.ndarray) -> np.ndarray:
    """(z, y, x, C) of entries[i] (C values each) at every level-0 cell whose centre brick
    ``chosen[i]`` holds, the finest such brick winning: coarse bricks are written first."""
    cx, cy, cz = pyramid.cells
    page = np.zeros((cz, cy, cx, entries.shape[1]), dtype=entries.dtype)
    maps = [[level.cell_bricks(axis, n) for axis, n in enumerate((cx, cy, cz))] for level in pyramid.levels]
    order = sorted(range(len(chosen)), key=lambda i: -chosen[i][0])
    for i in order:
        level, index = chosen[i]
        sel = []
        for axis in range(3):  # the cells of a brick are a run: the maps do not decrease
            cells = maps[level][axis]
            sel.append(slice(int(np.searchsorted(cells, index[axis], "left")),
                             int(np.searchsorted(cells, index[axis], "right"))))
        page[sel[2], sel[1], sel[0]] = entries[i]
    return page
