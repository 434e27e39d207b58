"""Section 15: bricked out-of-core volumes (core/bricks.py, core/gpu/bricks.py).

1. A volume that fits, bricked against the single texture, the camera at several distances:
   frame time (wall, each path's readback included, bricks resident: the per-frame plan and page
   table included), the bytes each frame samples from (the bricks it uses; the whole texture),
   and the bricked image's RMSE against the single texture's.
2. A large memory-mapped uint16 raw (made with numpy in a temporary folder, deleted after):
   the first image's time (cold: nothing of the pyramid built, a progressive pool that previews
   what it could not build in PROGRESSIVE_S; warm: a new ray caster, the pyramid's built part
   from the cache), the far view's final frame (its coarse bricks built), the host memory the
   process holds (RSS, and of it the anonymous part: what the memory maps' pages do not account
   for), a close-up's levels and the close-up crop check (crop_check).
3. A simulated 1 TiB uint16 multiscale store whose chunks are computed when read (never
   written): first image time and the voxels loaded per covered pixel, far and close, against
   the raw's at the same framing (the cost follows the screen, not the data).
"""

from __future__ import annotations

import resource
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bricks import BRICK_VOXELS, Level, Pyramid, attach, plan_frame, pyramid_of, volume_of
from ..camera import Camera
from ..gpu import Raycaster
from ..gpu.lod import build_pyramid, level_dims
from ..limits import describe_bytes
from ..transfer import ControlPoint, TransferFunction
from ..volume import Volume
from .config import render_settings
from .metrics import rmse
from .results import Section

# per bench level: the fitting volume's side, the raws' dims (x, y, z), the frame size, the
# repeats, whether the 1 TiB store runs
SIZES = {
    "full": {"fits": 256, "raw": ((1024, 1024, 1024), (2048, 2048, 1024)), "size": (256, 256), "repeats": 5,
             "tera": True},
    "quick": {"fits": 192, "raw": ((1024, 1024, 512),), "size": (192, 192), "repeats": 3, "tera": True},
    "smoke": {"fits": 64, "raw": ((128, 128, 96),), "size": (48, 48), "repeats": 1, "tera": False},
}
DISTANCES = (0.55, 0.8, 1.2, 2.0, 3.5, 6.0)  # camera distance over the default framing's
GPU_POOL = 1 << 30  # the budget of the large volumes' frames
TERA_DIMS = (8192, 8192, 8192)  # uint16: 1 TiB
SAMPLES = 256
CLOSE_SIZE = (128, 128)  # the close-up's frame: as many samples as level 0 has voxels across
# seconds a first image (a viewport's, progressive) spends building bricks before it previews the rest
PROGRESSIVE_S = 2.0
CROP_HALF = 48  # the crop check's column: level-0 voxels either side of its axis


@dataclass(kw_only=True)
class DistancePoint:
    distance: float  # over the default camera's
    single_ms: float
    bricked_ms: float
    plan_ms: float  # of bricked_ms: choosing the bricks and making the page table (CPU)
    single_bytes: int
    bricked_bytes: int
    rmse: float
    levels: dict[int, int]


@dataclass(kw_only=True)
class LargeVolume:
    label: str
    dims: list[int]
    nbytes: int
    # the far view's final frame after the first image: its coarse bricks built (None: computed levels)
    build_s: float | None
    first_cold_s: float  # the first image, nothing built before (a progressive pool: previews)
    first_warm_s: float | None  # the first image of a new ray caster, the pyramid from the cache
    rss_bytes: int
    anon_bytes: int
    peak_rss_bytes: int
    far_voxels_per_pixel: float
    close_voxels_per_pixel: float
    close_levels: dict[int, int]
    close_coarsened: bool
    first_previews: int = 0  # bricks of the first image shown as previews
    warm_previews: int = 0
    close_s: float | None = None  # the close-up's final frame
    crop_rmse: float | None = None  # crop_check: the close-up column against its single texture
    crop_levels: dict[int, int] = field(default_factory=dict)


@dataclass(kw_only=True)
class BricksSection(Section):
    fits_dims: list[int]
    size: list[int]
    repeats: int
    settings: str
    points: list[DistancePoint]
    large: list[LargeVolume] = field(default_factory=list)


def smooth_field(z: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The bench's volume at box coordinates in [0, 1]: ripples in a soft ball (uint16)."""
    ball = np.clip(1.2 - 2.4 * np.sqrt((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2), 0.0, 1.0)
    ripples = 0.55 + 0.45 * np.sin(23.0 * x + 7.0 * y) * np.cos(19.0 * z - 5.0 * x)
    return (ball * ripples * 65535.0).astype(np.uint16)


def _grid(shape, start=(0, 0, 0), spacing=(1.0, 1.0, 1.0), dims=None):
    """Box coordinates (z, y, x broadcastable) of voxel centres start.. of a grid of ``dims``."""
    dims = dims or shape
    return [((np.arange(n) + s + 0.5) * f / d).reshape([-1 if i == a else 1 for i in range(3)])
            for a, (n, s, f, d) in enumerate(zip(shape, start, spacing, dims, strict=True))]


class ComputedLevel:
    """A level of the simulated store: (z, y, x) slices computed from smooth_field when read."""

    def __init__(self, dims: tuple[int, int, int], factor: int, full: tuple[int, int, int]) -> None:
        self.shape = dims[::-1]
        self.dtype = np.dtype(np.uint16)
        self.factor = factor
        self.full = full[::-1]

    def __getitem__(self, key: tuple[slice, slice, slice]) -> np.ndarray:
        starts = [k.start or 0 for k in key]
        counts = [min(k.stop if k.stop is not None else n, n) - s for k, s, n in zip(key, starts, self.shape, strict=True)]
        z, y, x = _grid(counts, starts, (self.factor,) * 3, self.full)
        return smooth_field(z, y, x)


def tera_pyramid() -> Pyramid:
    levels, k = [], 0
    while True:
        dims = level_dims(TERA_DIMS, k)
        levels.append(Level(ComputedLevel(dims, 1 << k, TERA_DIMS), (float(1 << k),) * 3))
        if max(dims) <= BRICK_VOXELS:
            break
        k += 1
    return Pyramid(levels, "simulated 1 TiB store")


def bench_tf() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0.1, 0.2, 0.6), 0.0), ControlPoint(0.35, (0.2, 0.5, 1.0), 0.0),
                             ControlPoint(0.7, (1.0, 0.7, 0.3), 0.35), ControlPoint(1.0, (1.0, 0.95, 0.8), 0.9)],
                            name="bench ripples")


def camera_at(extent: np.ndarray, distance: float) -> Camera:
    centre = np.asarray(extent) / 2.0
    direction = np.array((0.62, -0.7, 0.36))
    direction /= np.linalg.norm(direction)
    return Camera.perspective(centre + direction * 2.4 * distance, centre, (0, 0, 1), 30)


def close_camera(extent: np.ndarray) -> Camera:
    """Inside the ball's material, looking in: the nearest visible bricks are at the eye, so any
    level 0 is fine enough for (a voxel of a 8192^3 volume spans a pixel 0.02 box units from the
    eye here)."""
    extent = np.asarray(extent)
    return Camera.perspective(extent * np.array((0.52, 0.22, 0.5)), extent * np.array((0.45, 0.8, 0.5)), (0, 0, 1), 40)


def _timed(rc: Raycaster, volume: Volume, tf, camera, settings, size, repeats: int) -> tuple[float, np.ndarray]:
    image = rc.render(volume, tf, camera, size, settings)  # warm: programs, tables, bricks
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        image = rc.render(volume, tf, camera, size, settings)
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times)), image


def _memory() -> tuple[int, int, int]:
    """(RSS, its anonymous part, peak RSS) of this process, bytes (Linux; 0 elsewhere)."""
    rss = anon = 0
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1]) * 1024
                elif line.startswith("RssAnon:"):
                    anon = int(line.split()[1]) * 1024
    except OSError:
        pass
    return rss, anon, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def close_settings(volume: Volume, settings):
    """A step of one level-0 voxel: the close-up needs level 0 where a voxel is a pixel or more."""
    samples = int(min(16384, np.ceil(volume.diagonal / float(np.min(volume.extent / np.array(pyramid_of(volume).dims))))))
    return settings.replace(samples=samples)


def crop_check(rc: Raycaster, volume: Volume, tf, settings, size: tuple[int, int], centre: tuple[int, int],
               half: int) -> tuple[float, np.ndarray, np.ndarray, dict[int, int]]:
    """The close-up crop check: a camera just in front of the y = 0 face, looking along +y down
    a column of level-0 voxels x, z in centre +- ``half``, its view inside that column all the
    way through; the bricked final frame (the levels the plan chooses) against the single
    texture of the column's voxels, cut from level 0 (the same box units where y is the longest
    axis: the column keeps it whole). (RMSE, bricked image, reference, bricks by level)."""
    pyramid = pyramid_of(volume)
    nx, ny, nz = pyramid.dims
    cx, cz = centre
    x0, x1, z0, z1 = cx - half, cx + half, cz - half, cz + half
    if not (0 <= x0 < x1 <= nx and 0 <= z0 < z1 <= nz) or ny < max(nx, nz):
        raise ValueError(f"crop {x0}..{x1} x {z0}..{z1} does not fit {pyramid.dims} with y longest")
    voxel = volume.extent / np.array(pyramid.dims, dtype=np.float64)
    gap = 8 * voxel[1]
    eye = np.array((cx * voxel[0], -gap, cz * voxel[2]))
    # the frustum's half width at the far face: 0.8 of the column's
    fov = float(np.degrees(2 * np.arctan(0.8 * half * voxel[0] / (gap + volume.extent[1]))))
    camera = Camera.perspective(eye, eye + np.array((0.0, 1.0, 0.0)), (0, 0, 1), fov)
    column = Volume(np.ascontiguousarray(pyramid.levels[0].data[z0:z1, :, x0:x1]), volume.spacing, volume.window,
                    name=f"{volume.name} column")
    bricked = rc.render(volume, tf, camera, size, settings)
    levels = rc.last_bricks.plan.levels()
    offset = np.array((x0 * voxel[0], 0.0, z0 * voxel[2]))
    samples = max(1, round(settings.samples * column.diagonal / volume.diagonal))  # the same step
    column_camera = Camera.perspective(eye - offset, eye - offset + np.array((0.0, 1.0, 0.0)), (0, 0, 1), fov)
    reference = rc.render(column, tf, column_camera, size, settings.replace(samples=samples))
    return rmse(bricked, reference), bricked, reference, levels


def _per_pixel(rc: Raycaster, image: np.ndarray) -> float:
    covered = max(int(np.count_nonzero(image[..., 3] > 1e-3)), 1)
    return rc.last_bricks.loaded_voxels / covered


def _plan_ms(rc: Raycaster, volume: Volume, camera, size, settings, repeats: int) -> float:
    """The median wall time of plan_frame alone for this view (no transfer-function culling)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        plan_frame(pyramid_of(volume), camera, size, volume.extent, settings.step(volume.diagonal), rc.bricks.slots)
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def measure_fits(ctx, sizes: dict) -> tuple[list[DistancePoint], list[int]]:
    side = sizes["fits"]
    z, y, x = _grid((side, side, side))
    volume = Volume(smooth_field(z, y, x), name="ripples")
    bricked = Volume(volume.data.copy(), name="ripples bricked")  # a pyramid is attached to its voxels
    attach(bricked, build_pyramid(bricked.data, bricked.name))
    tf, size = bench_tf(), tuple(sizes["size"])
    settings = render_settings(samples=SAMPLES, rays=1, jitter=False, empty_skipping=True)
    rc = ctx.raycaster
    points = []
    with ctx.progress(len(DISTANCES), "bricks: distances") as bar:
        for distance in DISTANCES:
            camera = camera_at(volume.extent, distance)
            single_ms, single = _timed(rc, volume, tf, camera, settings, size, sizes["repeats"])
            bricked_ms, image = _timed(rc, bricked, tf, camera, settings, size, sizes["repeats"])
            frame = rc.last_bricks
            plan_ms = _plan_ms(rc, bricked, camera, size, settings, sizes["repeats"])
            points.append(DistancePoint(distance=distance, single_ms=single_ms, bricked_ms=bricked_ms, plan_ms=plan_ms,
                                        single_bytes=int(volume.data.nbytes),
                                        bricked_bytes=frame.loaded_voxels * volume.data.itemsize,
                                        rmse=rmse(image, single), levels=frame.plan.levels()))
            bar.update()
    return points, [side] * 3


def measure_raw(dims: tuple[int, int, int], tf, settings, size) -> LargeVolume:
    folder = Path(tempfile.mkdtemp(prefix="volray-bricks-"))
    try:
        path = folder / "big.raw"
        shape = dims[::-1]
        out = np.memmap(path, dtype=np.uint16, mode="w+", shape=shape)
        planes = max(1, (64 << 20) // (dims[0] * dims[1] * 2))
        for start in range(0, shape[0], planes):
            count = min(planes, shape[0] - start)
            z, y, x = _grid((count, shape[1], shape[2]), (start, 0, 0), dims=shape)
            out[start:start + count] = smooth_field(z, y, x)
        out.flush()
        del out
        cache = folder / "cache"
        mapped = np.memmap(path, dtype=np.uint16, mode="r", shape=shape)
        volume = Volume(mapped, name="big.raw", window=(0.0, 65535.0))
        far = camera_at(volume.extent, 1.2)
        start = time.perf_counter()
        attach(volume, build_pyramid(mapped, volume.name, cache=cache, progress=True))  # lazy: nothing built
        with Raycaster(gpu_memory_budget=GPU_POOL, bricked=True) as rc:
            rc.bricks.progressive = PROGRESSIVE_S
            image = rc.render(volume, tf, far, size, settings)
            first_cold = time.perf_counter() - start
            previews = rc.last_bricks.previews
            far_per_pixel = _per_pixel(rc, image)
            rc.bricks.progressive = None  # final frames: every brick built
            start = time.perf_counter()
            rc.render(volume, tf, far, size, settings)
            final_far = time.perf_counter() - start
            start = time.perf_counter()
            close = rc.render(volume, tf, close_camera(volume.extent), CLOSE_SIZE, close_settings(volume, settings))
            close_s = time.perf_counter() - start
            close_frame = rc.last_bricks
            close_per_pixel = _per_pixel(rc, close)
            crop = crop_check(rc, volume, tf, close_settings(volume, settings), CLOSE_SIZE,
                              (dims[0] // 2, dims[2] // 2), CROP_HALF)
        warm_volume = Volume(np.memmap(path, dtype=np.uint16, mode="r", shape=shape), name="big.raw",
                             window=(0.0, 65535.0))
        start = time.perf_counter()
        attach(warm_volume, build_pyramid(warm_volume.data, warm_volume.name, cache=cache))
        with Raycaster(gpu_memory_budget=GPU_POOL, bricked=True) as rc:
            rc.bricks.progressive = PROGRESSIVE_S
            rc.render(warm_volume, tf, far, size, settings)
            first_warm = time.perf_counter() - start
            warm_previews = rc.last_bricks.previews
        rss, anon, peak = _memory()
        return LargeVolume(label=f"memory-mapped raw, {describe_bytes(mapped.nbytes)}", dims=list(dims),
                           nbytes=int(mapped.nbytes), build_s=final_far, first_cold_s=first_cold,
                           first_warm_s=first_warm, rss_bytes=rss, anon_bytes=anon, peak_rss_bytes=peak,
                           far_voxels_per_pixel=far_per_pixel, close_voxels_per_pixel=close_per_pixel,
                           close_levels=close_frame.plan.levels(), close_coarsened=close_frame.plan.coarsened,
                           first_previews=previews, warm_previews=warm_previews, close_s=close_s,
                           crop_rmse=crop[0], crop_levels=crop[3])
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def measure_tera(tf, settings, size) -> LargeVolume:
    start = time.perf_counter()
    pyramid = tera_pyramid()
    volume = volume_of(pyramid)
    with Raycaster(gpu_memory_budget=GPU_POOL) as rc:
        image = rc.render(volume, tf, camera_at(volume.extent, 1.2), size, settings)
        first = time.perf_counter() - start
        far_per_pixel = _per_pixel(rc, image)
        close = rc.render(volume, tf, close_camera(volume.extent), CLOSE_SIZE, close_settings(volume, settings))
        close_frame = rc.last_bricks
        close_per_pixel = _per_pixel(rc, close)
    rss, anon, peak = _memory()
    nbytes = int(np.prod(TERA_DIMS)) * 2
    return LargeVolume(label=f"simulated multiscale store, {describe_bytes(nbytes)}", dims=list(TERA_DIMS),
                       nbytes=nbytes, build_s=None, first_cold_s=first, first_warm_s=None, rss_bytes=rss,
                       anon_bytes=anon, peak_rss_bytes=peak, far_voxels_per_pixel=far_per_pixel,
                       close_voxels_per_pixel=close_per_pixel, close_levels=close_frame.plan.levels(),
                       close_coarsened=close_frame.plan.coarsened)


def run(ctx) -> Section:
    sizes = SIZES[ctx.config.level]
    points, dims = measure_fits(ctx, sizes)
    tf = bench_tf()
    settings = render_settings(samples=SAMPLES, rays=1, jitter=False, empty_skipping=True)
    size = tuple(sizes["size"])
    large = [measure_raw(dims, tf, settings, size) for dims in sizes["raw"]]
    if sizes["tera"]:
        large.append(measure_tera(tf, settings, size))
    return BricksSection(fits_dims=dims, size=list(size), repeats=sizes["repeats"],
                         settings=f"{settings.classification}, {SAMPLES} samples, rays={settings.rays}, unlit",
                         points=points, large=large)
