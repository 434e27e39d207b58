"""Levels of detail of a volume for a GPU that cannot hold it whole: each level halves every
axis by a 2 x 2 x 2 box filter (an odd last voxel is averaged with itself), so level L has
ceil(n / 2^L) voxels per axis. The texture still spans the volume's box: its spacing grows by
n / ceil(n / 2^L) per axis.

A bricked volume (core/bricks.py) uses the same filter for its pyramid, whose level L spans
2^L level-0 voxels a voxel instead (the pyramid's box grows by up to 2^L - 1 voxels at the far
edge): :func:`build_pyramid` makes it in memory for an array, with progress (tqdm); for a
memory-mapped file its levels (:class:`LazyLevel`) lie in a cache folder (VOLRAY_CACHE, else
~/.cache/volray/pyramids), each region built from the finer level the first time a brick reads
it and kept there for the next run, so no frame waits for the whole pyramid."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..bricks import BRICK_VOXELS, MAX_LEVELS, Level, Pyramid
from ..limits import check_claim
from ..occupancy import BRICK, brick_ranges

CACHE_ENV = "VOLRAY_CACHE"
# planes built or scanned per step when a pyramid is made from a memory map: the memory beside it
_SLAB_BYTES = 64 << 20


def level_dims(dims: tuple[int, ...], level: int) -> tuple[int, ...]:
    return tuple(-(-n // (1 << level)) for n in dims)


def level_spacing(spacing: tuple[float, ...], dims: tuple[int, ...], level: int) -> tuple[float, ...]:
    """The spacing that keeps the box of ``dims`` x ``spacing`` at ``level``."""
    return tuple(s * n / m for s, n, m in zip(spacing, dims, level_dims(dims, level), strict=True))


def texture_bytes(dims: tuple[int, ...], dtype: np.dtype) -> int:
    return int(np.prod(dims, dtype=np.int64)) * np.dtype(dtype).itemsize


def _halve(data: np.ndarray, axis: int) -> np.ndarray:
    n = data.shape[axis]

    def part(start: int | None, stop: int | None = None, step: int | None = None) -> tuple[slice, ...]:
        return (slice(None),) * axis + (slice(start, stop, step),)

    # strided views, not index arrays (a gather): the same sums, several times faster
    even = np.array(data[part(0, None, 2)], dtype=np.float32)
    even[part(0, n // 2)] += data[part(1, None, 2)]
    if n % 2:
        even[part(n // 2, None)] += data[part(n - 1, None)]  # the last pairs itself
    even *= 0.5
    return even


def downsample(data: np.ndarray, level: int, name: object = "the volume") -> np.ndarray:
    """``data`` (z, y, x) box-filtered to ``level``, in its own dtype (integers rounded)."""
    check_claim(name, texture_bytes(level_dims(data.shape, 1), np.float32) * 2, "the level-of-detail copy")
    out = data
    for _ in range(level):
        for axis in range(3):
            if out.shape[axis] > 1:
                out = _halve(out, axis)
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        return np.clip(np.rint(out), info.min, info.max).astype(data.dtype)
    return np.asarray(out, dtype=data.dtype)


def pyramid_levels(dims: tuple[int, int, int]) -> int:
    """Levels of a pyramid built here: halving until one brick holds the whole level."""
    levels = 1
    while max(level_dims(dims, levels - 1)) > BRICK_VOXELS and levels < MAX_LEVELS:
        levels += 1
    return levels


def cache_folder() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "volray" / "pyramids")


def build_pyramid(data: np.ndarray, name: str = "volume", cache: Path | None = None,
                  progress: bool = False) -> Pyramid:
    """A pyramid of ``data`` (z, y, x): level 0 is ``data`` itself, each further level its 2 x 2 x 2
    box filter, built once: into ``cache`` (default cache_folder()) for a memory-mapped file,
    kept there for the next run, else in memory; brick value ranges for every level, and for
    level 0 also per core.occupancy.BRICK^3 (the ray caster's empty-space skipping reads those)."""
    mapped = isinstance(data, np.memmap) and getattr(data, "filename", None)
    folder = None
    if mapped:
        stat = os.stat(data.filename)
        key = json.dumps([os.path.abspath(data.filename), stat.st_size, stat.st_mtime_ns, int(data.offset),
                          list(data.shape), data.dtype.str, BRICK_VOXELS])
        folder = (cache or cache_folder()) / hashlib.sha1(key.encode()).hexdigest()[:20]
    dims = (data.shape[2], data.shape[1], data.shape[0])
    count = pyramid_levels(dims)
    if folder is not None and not (folder / "done.json").exists():
        return _lazy_pyramid(data, name, folder, count, progress)
    arrays = [data]
    done = folder is not None and (folder / "done.json").exists()
    steps = _progress(count - 1 + count, f"pyramid of {name}", progress and not done)
    for level in range(1, count):
        shape = level_dims(dims, level)[::-1]
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"level{level}.raw"
            mode = "r" if done else "w+"
            arrays.append(np.memmap(path, dtype=data.dtype, mode=mode, shape=shape))
        else:
            arrays.append(np.empty(shape, dtype=data.dtype))
        if not done:
            _halve_into(arrays[level - 1], arrays[level], name)
            steps.update()
    ranges = {}
    if done:
        with np.load(folder / "ranges.npz") as saved:
            ranges = {level: (saved[f"lo{level}"], saved[f"hi{level}"]) for level in range(count)}
            fine = (saved["fine_lo"], saved["fine_hi"])
    else:
        fine = _slab_ranges(data, BRICK)
        ranges[0] = _coarser_ranges(fine, BRICK_VOXELS // BRICK)  # one pass over level 0 for both
        steps.update()
        for level, array in enumerate(arrays[1:], start=1):
            ranges[level] = _slab_ranges(array, BRICK_VOXELS)
            steps.update()
        if folder is not None:
            for array in arrays[1:]:
                array.flush()
            np.savez(folder / "ranges.npz", **{f"lo{k}": lo for k, (lo, _) in ranges.items()},
                     **{f"hi{k}": hi for k, (_, hi) in ranges.items()}, fine_lo=fine[0], fine_hi=fine[1])
            (folder / "done.json").write_text(json.dumps({"levels": count, "name": str(name)}))
    steps.close()
    levels = [Level(array, (float(1 << k),) * 3) for k, array in enumerate(arrays)]
    return Pyramid(levels, str(name), ranges, fine)


# a LazyLevel tracks what is built in blocks of this many voxels a side (of its own level)
LAZY_BLOCK = 8


class LazyLevel:
    """Level L >= 1 of a memory-mapped file's pyramid, (z, y, x), in a file of the cache folder
    (sparse until written): a read builds the blocks it touches that are not built yet from the
    finer level (itself lazy, down to the data), by core.gpu.lod.downsample, so the values are
    the eager build's; which blocks are built is saved beside the file (built<L>.npy)."""

    def __init__(self, finer, root: np.ndarray, level: int, folder: Path, name: object,
                 progress: bool = False) -> None:
        self.finer, self.root, self.level, self.name = finer, root, level, name
        self.progress = progress  # a bar (tqdm) for a build of more than one slab
        self.shape = level_dims(root.shape, level)
        self.dtype = root.dtype
        self.path = folder / f"level{level}.raw"
        self.built_path = folder / f"built{level}.npy"
        blocks = tuple(-(-n // LAZY_BLOCK) for n in self.shape)
        self.built = np.zeros(blocks, bool)
        if self.path.exists() and self.built_path.exists():
            saved = np.load(self.built_path)
            if saved.shape == blocks:
                self.built = saved
        if not self.path.exists() or self.path.stat().st_size != texture_bytes(self.shape, self.dtype):
            self.built[...] = False
            with open(self.path, "wb") as fh:  # sparse: only what is built takes disk
                fh.truncate(texture_bytes(self.shape, self.dtype))
        self.store = np.memmap(self.path, dtype=self.dtype, mode="r+", shape=self.shape)
        self.changed = False  # blocks built since the latest save()

    def _blocks(self, key) -> tuple[slice, ...]:
        """The blocks (z, y, x) that the basic slices ``key`` of this level touch."""
        out = []
        for part, n in zip(key, self.shape, strict=True):
            start, stop, _ = part.indices(n)
            out.append(slice(start // LAZY_BLOCK, max(-(-stop // LAZY_BLOCK), start // LAZY_BLOCK + 1)))
        return tuple(out)

    def is_built(self, key) -> bool:
        return bool(self.built[self._blocks(key)].all())

    def finer_built(self, key) -> bool:
        """Whether the finer voxels under ``key`` are there (built, or the data): building it
        then reads only those, not the levels below."""
        finer = tuple(slice(2 * s.start, 2 * s.stop) for s in (slice(*part.indices(n)[:2]) for part, n in
                                                                   zip(key, self.shape, strict=True)))
        check = getattr(self.finer, "is_built", None)
        return check is None or bool(check(finer))

    def ensure(self, key) -> None:
        """Builds the blocks under ``key`` (all of them once one is missing: the same values)."""
        blocks = self._blocks(key)
        if self.built[blocks].all():
            return
        zs, ys, xs = (slice(b.start * LAZY_BLOCK, min(b.stop * LAZY_BLOCK, n))
                      for b, n in zip(blocks, self.shape, strict=True))
        # slabs of whole blocks whose finer voxels take about _SLAB_BYTES: never a whole level at once
        plane = 4 * (ys.stop - ys.start) * (xs.stop - xs.start) * 4  # float32, two finer planes a plane
        step = max(1, _SLAB_BYTES // max(plane * LAZY_BLOCK, 1)) * LAZY_BLOCK
        starts = range(zs.start, zs.stop, step)
        bar = _progress(len(starts), f"level {self.level} of {self.name}", self.progress and len(starts) > 1)
        for start in starts:
            region = (slice(start, min(start + step, zs.stop)), ys, xs)
            # the finer level's voxels 2k and 2k + 1 make voxel k (an odd last one pairs itself)
            finer = tuple(slice(2 * r.start, min(2 * r.stop, n)) for r, n in zip(region, self.finer.shape, strict=True))
            self.store[region] = downsample(np.asarray(self.finer[finer]), 1, self.name)
            self.built[region[0].start // LAZY_BLOCK:-(-region[0].stop // LAZY_BLOCK), blocks[1], blocks[2]] = True
            self.changed = True
            bar.update()
        bar.close()

    def __getitem__(self, key) -> np.ndarray:
        key = tuple(key) + (slice(None),) * (3 - len(tuple(key)))
        self.ensure(key)
        return np.asarray(self.store[key])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        data = self[(slice(None),) * 3]
        return data if dtype is None else data.astype(dtype)

    def preview(self, key) -> np.ndarray:
        """The voxels of basic slices ``key`` without building: built ones as they are, else the
        data's voxel nearest each voxel's centre (a strided read: a level-L read touches about
        1/4^L of the data's pages)."""
        if self.is_built(key):
            return np.asarray(self.store[key])
        span = 1 << self.level
        picks, strided = [], []
        for part, n, n0 in zip(key, self.shape, self.root.shape, strict=True):
            start, stop, _ = part.indices(n)
            pick = np.minimum(np.arange(start, stop) * span + span // 2, n0 - 1)
            picks.append(pick)
            strided.append(slice(int(pick[0]), int(pick[-1]) + 1, span))
        if all(len(range(*cut.indices(n0))) == len(pick)
               for cut, pick, n0 in zip(strided, picks, self.root.shape, strict=True)):
            return np.array(self.root[tuple(strided)])  # a strided view: rows, not a gather
        return np.asarray(self.root[np.ix_(*picks)])  # the far edge's last voxel repeats

    def save(self) -> None:
        """Writes the built voxels and the map of built blocks (the next run reads them)."""
        if self.changed:
            self.store.flush()
            np.save(self.built_path, self.built)
            self.changed = False


def _lazy_pyramid(data: np.memmap, name: object, folder: Path, count: int, progress: bool) -> Pyramid:
    """A pyramid of lazily built levels (LazyLevel) in ``folder``. Value ranges are not known
    without a pass over the data: level 0's bricks start as holding the whole value range (the
    ray caster's empty-space skipping then reads them per brick), and each brick read notes its
    own (Pyramid.brick)."""
    folder.mkdir(parents=True, exist_ok=True)
    arrays: list = [data]
    for level in range(1, count):
        arrays.append(LazyLevel(arrays[-1], data, level, folder, name, progress))
    cells = tuple(-(-n // BRICK_VOXELS) for n in data.shape)
    if data.dtype.kind == "f":
        low, high = -float(np.finfo(np.float32).max), float(np.finfo(np.float32).max)
    else:
        low, high = float(np.iinfo(data.dtype).min), float(np.iinfo(data.dtype).max)
    levels = [Level(array, (float(1 << k),) * 3) for k, array in enumerate(arrays)]
    return Pyramid(levels, str(name), {0: (np.full(cells, low), np.full(cells, high))})


def _halve_into(source: np.ndarray, target: np.ndarray, name: object) -> None:
    """target = source box-filtered by two (core.gpu.lod.downsample), a slab of planes at a time."""
    plane = max(int(np.prod(source.shape[1:])) * 4, 1)
    slab = max(2, (_SLAB_BYTES // plane) // 2 * 2)
    for start in range(0, source.shape[0], slab):
        piece = np.asarray(source[start:start + slab])
        target[start // 2:start // 2 + -(-piece.shape[0] // 2)] = downsample(piece, 1, name)


def _coarser_ranges(ranges: tuple[np.ndarray, np.ndarray], group: int) -> tuple[np.ndarray, np.ndarray]:
    """The ranges of bricks ``group`` times as large per axis: the aprons of the small bricks a
    large one holds cover its own apron exactly."""
    lo, hi = ranges
    for axis in range(3):
        starts = np.arange(0, lo.shape[axis], group)
        lo, hi = np.minimum.reduceat(lo, starts, axis=axis), np.maximum.reduceat(hi, starts, axis=axis)
    return lo, hi


def _slab_ranges(array: np.ndarray, brick: int) -> tuple[np.ndarray, np.ndarray]:
    """Each brick^3's value range with its apron (core.occupancy.brick_ranges), a slab of
    whole bricks (and the apron planes) of about _SLAB_BYTES at a time."""
    nz = array.shape[0]
    per_slab = max(1, _SLAB_BYTES // max(int(np.prod(array.shape[1:])) * array.itemsize * brick, 1)) * brick
    los, his = [], []
    for start in range(0, nz, per_slab):
        end = min(start + per_slab, nz)
        slab = np.asarray(array[max(start - 1, 0):min(end + 1, nz)])
        first = 1 if start else 0  # the slab's own planes begin after the apron plane
        for z in range(start, end, brick):
            planes = slab[max(z - 1, 0) - start + first:min(z + brick + 1, nz) - start + first]
            los.append(brick_ranges(planes.min(axis=0)[None], brick)[0][0])
            his.append(brick_ranges(planes.max(axis=0)[None], brick)[1][0])
    return np.stack(los), np.stack(his)


class _NoProgress:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, what: str, shown: bool):
    """A tqdm bar where tqdm is installed and ``shown``, else nothing."""
    if not shown:
        return _NoProgress()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoProgress()
    return tqdm(total=total, desc=what, unit="step")
