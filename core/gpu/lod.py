"""Levels of detail of a volume for a GPU that cannot hold it whole: each level halves every
axis by a 2 x 2 x 2 box filter (an odd last voxel is averaged with itself), so level L has
ceil(n / 2^L) voxels per axis. The texture still spans the volume's box: its spacing grows by
n / ceil(n / 2^L) per axis.

A bricked volume (core/bricks.py) uses the same filter for its pyramid, whose level L spans
2^L level-0 voxels a voxel instead (the pyramid's box grows by up to 2^L - 1 voxels at the far
edge): :func:`build_pyramid` makes it once, into a cache folder for a memory-mapped file
(VOLRAY_CACHE, else ~/.cache/volray/pyramids), in memory otherwise, with progress (tqdm)."""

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
    even = np.take(data, np.arange(0, n, 2), axis=axis).astype(np.float32)
    odd = np.take(data, np.minimum(np.arange(1, n + 1, 2), n - 1), axis=axis)  # the last pairs itself
    even += odd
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
