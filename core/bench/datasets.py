"""The paper's six datasets: the two that ship in ../shared/volumes, and deterministic synthetic
stand-ins with the dims and bit depth of the four that could not be brought here.

A stand-in is meant to load the renderer the way the real scan does, not to look like it in
detail: solid objects with soft (CT-like) boundaries over a noisy near-empty background, so
that empty-space skipping (coherence), early ray termination and texture-cache behaviour are
plausible. Shapes are evaluated on a coarse grid and upsampled trilinearly, which keeps the
512 x 512 x 361 16-bit Bunny (~190 MB) to a few seconds of NumPy.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Camera, default_camera
from ..transfer import ControlPoint, TransferFunction
from ..volume import Volume

ROOT = Path(__file__).resolve().parents[2]
# VOLRAY_SHARED_VOLUMES names the folder where the checkout has no ../shared beside it (a git
# worktree elsewhere, the GPU machine: tools/gpu_bench.sh sets it)
SHARED_VOLUMES = Path(os.environ.get("VOLRAY_SHARED_VOLUMES") or ROOT.parent / "shared" / "volumes")

# Coarse grids stay below this many voxels; detail above it comes from the noise.
_COARSE_VOXELS = 2_000_000


@dataclass(frozen=True)
class DatasetSpec:
    """One row of the paper's Table 1 and how we obtain its volume here."""

    key: str
    title: str
    dims: tuple[int, int, int]  # (W, H, D)
    bits: int
    file: str | None = None  # in ../shared/volumes; None: a synthetic stand-in
    full_only: bool = False  # too big for --quick
    # The paper's GeForce 560 frames per second, (without, with) coherence.
    paper_fps: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)

    @property
    def real(self) -> bool:
        return self.file is not None


def _paper(post_ftb, post_btf, pre_ftb, pre_btf) -> dict[tuple[str, str], tuple[float, float]]:
    return {("post", "ftb"): post_ftb, ("post", "btf"): post_btf,
            ("preint", "ftb"): pre_ftb, ("preint", "btf"): pre_btf}


# PAPER.md section 8, row by row.
DATASETS: tuple[DatasetSpec, ...] = (
    DatasetSpec("bucky", "Bucky Ball", (32, 32, 32), 8, "Bucky.pvm",
                paper_fps=_paper((120, 142), (82, 119), (150, 152), (75, 140))),
    DatasetSpec("daisy", "Daisy Pollen Grain", (192, 180, 168), 8, "Daisy.pvm",
                paper_fps=_paper((59, 100), (58, 98), (66, 108), (66, 112))),
    DatasetSpec("engine", "Engine Block", (256, 256, 256), 8,
                paper_fps=_paper((71, 118), (67, 130), (74, 110), (71, 130))),
    DatasetSpec("bonsai", "Bonsai Tree", (512, 512, 154), 8,
                paper_fps=_paper((61, 128), (63, 89), (66, 114), (51, 90))),
    DatasetSpec("bunny", "Stanford Bunny", (512, 512, 361), 16, full_only=True,
                paper_fps=_paper((36, 92), (38, 79), (38, 47), (34, 44))),
    DatasetSpec("orange", "Orange", (256, 256, 64), 8,
                paper_fps=_paper((61, 86), (75, 98), (84, 100), (60, 120))),
)
BY_KEY = {d.key: d for d in DATASETS}


@dataclass
class Dataset:
    spec: DatasetSpec
    volume: Volume
    tf: TransferFunction  # haze + shell: the accuracy sections' TF
    camera: Camera
    source: str  # "file ../shared/volumes/X.pvm" or "synthetic stand-in (seed N)"
    tf_solid: TransferFunction | None = None  # haze + shell + opaque interior: the timing sections' TF


def load(spec: DatasetSpec, shared: Path = SHARED_VOLUMES) -> tuple[Dataset | None, str]:
    """The dataset, or None and the reason it cannot be had (a missing file or reader)."""
    if spec.real:
        path = shared / spec.file
        if not path.is_file():
            return None, f"{path} is absent"
        from ..io import open_volume

        try:
            volume = open_volume(path)
        except Exception as e:  # the PVM reader may not exist yet: skip, say why
            return None, f"cannot open {path.name} yet ({type(e).__name__}: {e})"
        if tuple(volume.dims) != spec.dims:
            return None, f"{path.name} has dims {volume.dims}, the paper's {spec.key} is {spec.dims}"
        source = f"`../shared/volumes/{spec.file}`"
    else:
        volume = make_standin(spec.key)
        source = f"synthetic stand-in (seed {_SEEDS[spec.key]})"
    return Dataset(spec, volume, transfer_function(spec.key), default_camera(volume.extent), source,
                   transfer_function(spec.key, solid=True)), ""


# -- transfer functions ----------------------------------------------------------------------
def _tf(name: str, points: list[tuple[float, tuple[float, float, float], float]]) -> TransferFunction:
    return TransferFunction([ControlPoint(s, c, a) for s, c, a in points], name=name)


def transfer_function(key: str, solid: bool = False) -> TransferFunction:
    """A faint haze over the material plus one sharp, bright, nearly opaque shell: both smooth
    and sharp classification on every dataset (the shell is what post-classification misses).
    Positions in s were chosen from each volume's histogram. ``solid``: the material inside the
    shell stays opaque (0.5 per unit), as in the usual surface-like renderings of the paper's
    timings, so that rays end early inside objects (Table 1 and the speed sections)."""
    haze, shell, solid_color = (0.15, 0.35, 0.85), (1.0, 0.75, 0.35), (0.9, 0.9, 0.85)
    levels = {  # (haze from, haze to, shell centre, shell half-width)
        "bucky": (0.10, 0.55, 0.70, 0.04),
        "daisy": (0.30, 0.55, 0.62, 0.03),
        "engine": (0.12, 0.35, 0.45, 0.03),
        "bonsai": (0.15, 0.40, 0.60, 0.03),
        "bunny": (0.08, 0.30, 0.45, 0.02),
        "orange": (0.15, 0.40, 0.55, 0.03),
    }
    lo, hi, c, w = levels[key]
    inside = 0.5 if solid else 0.0
    return _tf(f"{key}:haze+shell" + ("+solid" if solid else ""), [
        (0.0, haze, 0.0), (lo, haze, 0.0), (hi, haze, 0.02),
        (c - w, shell, 0.0), (c, shell, 0.85), (c + w, solid_color, inside), (1.0, solid_color, inside)])


# -- synthetic stand-ins ---------------------------------------------------------------------
_SEEDS = {"engine": 5101, "bonsai": 5102, "bunny": 5103, "orange": 5104}


def cell_centres(shape_zyx: tuple[int, int, int]):
    """Cell-centre coordinates in [-1, 1] per axis, as broadcastable (nz, ny, nx) float32
    arrays: shapes are squashed in flat boxes, as scans with unit spacing show them."""
    nz, ny, nx = shape_zyx
    out = []
    for n, axis in ((nx, 2), (ny, 1), (nz, 0)):
        c = ((np.arange(n, dtype=np.float32) + 0.5) / n - 0.5) * 2.0
        shape = [1, 1, 1]
        shape[axis] = n
        out.append(c.reshape(shape))
    return out  # x, y, z


def _soft(sdf: np.ndarray, width: float) -> np.ndarray:
    """Inside -> 1, outside -> 0, a linear ramp of ``width`` across the surface."""
    return np.clip(0.5 - sdf / width, 0.0, 1.0)


def _ellipsoid(x, y, z, c, r):
    # scaled-sphere distance: not exact, good enough for soft shapes
    q = np.sqrt(((x - c[0]) / r[0]) ** 2 + ((y - c[1]) / r[1]) ** 2 + ((z - c[2]) / r[2]) ** 2)
    return (q - 1.0) * min(r)


def _box(x, y, z, c, h):
    q = [np.abs(x - c[0]) - h[0], np.abs(y - c[1]) - h[1], np.abs(z - c[2]) - h[2]]
    outside = np.sqrt(sum(np.maximum(v, 0.0) ** 2 for v in q))
    return outside + np.minimum(np.maximum(np.maximum(q[0], q[1]), q[2]), 0.0)


def _cylinder_z(x, y, c, r):
    return np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2) - r


def _engine(x, y, z, rng, soft):
    block = _box(x, y, z, (0, 0, -0.1), (0.75, 0.45, 0.5))
    bores = np.min(np.stack(np.broadcast_arrays(*[_cylinder_z(x, y, (cx, 0.0), 0.17)
                                                  for cx in (-0.5, -0.17, 0.17, 0.5)])), axis=0)
    head = _box(x, y, z, (0, 0, 0.5), (0.65, 0.35, 0.12))
    metal = np.maximum(block, -bores)  # cylinder bores cut through the block
    liners = _soft(np.abs(bores) - 0.03, soft)  # denser sleeves around each bore
    return np.maximum(0.75 * np.maximum(_soft(metal, soft), 0.8 * _soft(head, soft)),
                      0.9 * liners * _soft(block, soft))


def _bonsai(x, y, z, rng, soft):
    pot = _soft(_box(x, y, z, (0, 0, -0.8), (0.55, 0.45, 0.15)), soft)
    bend = 0.2 * np.sin(2.5 * (z + 0.6))
    trunk = _soft(np.sqrt((x - bend) ** 2 + y ** 2) - 0.08 * (1.2 - z), soft) * (z > -0.7) * (z < 0.5)
    leaves = np.zeros(np.broadcast_shapes(x.shape, y.shape, z.shape), dtype=np.float32)
    for _ in range(60):
        c = rng.uniform((-0.75, -0.75, 0.0), (0.75, 0.75, 0.8))
        r = rng.uniform(0.1, 0.25)
        leaves = np.maximum(leaves, _soft(_ellipsoid(x, y, z, c, (r, r, 0.7 * r)), soft))
    return np.maximum(np.maximum(0.8 * pot, 0.7 * trunk), 0.45 * leaves)


def _bunny(x, y, z, rng, soft):
    body = _ellipsoid(x, y, z, (0.15, 0.0, -0.3), (0.7, 0.6, 0.6))
    head = _ellipsoid(x, y, z, (-0.5, 0.0, 0.35), (0.35, 0.3, 0.3))
    ear1 = _ellipsoid(x, y, z, (-0.6, -0.12, 0.72), (0.08, 0.07, 0.27))
    ear2 = _ellipsoid(x, y, z, (-0.45, 0.15, 0.72), (0.08, 0.07, 0.27))
    solid = np.minimum(np.minimum(body, head), np.minimum(ear1, ear2))
    shell = np.maximum(solid, -(solid + 0.05))  # a hollow ceramic figure: a 0.05 thick wall
    return 0.7 * _soft(shell, soft) + 0.1 * _soft(solid, soft)


def _orange(x, y, z, rng, soft):
    r = np.sqrt(x * x + y * y + (z / 0.9) ** 2)
    peel = _soft(np.abs(r - 0.82) - 0.05, soft)
    angle = np.arctan2(y, x)
    membranes = _soft(np.abs(np.sin(5.0 * angle)) * r - 0.02, soft) * (r < 0.78)
    pulp = 0.35 * _soft(r - 0.77, soft)
    return np.maximum(np.maximum(0.75 * peel, 0.6 * membranes), pulp)


_SHAPES: dict[str, Callable] = {"engine": _engine, "bonsai": _bonsai, "bunny": _bunny, "orange": _orange}


def _upsample_axis(a: np.ndarray, n: int, axis: int) -> np.ndarray:
    """Linear interpolation of cell-centred samples onto n cells along one axis."""
    m = a.shape[axis]
    x = np.clip((np.arange(n, dtype=np.float32) + 0.5) * (m / n) - 0.5, 0.0, m - 1)
    i0 = np.floor(x).astype(np.intp)
    i1 = np.minimum(i0 + 1, m - 1)
    shape = [1, 1, 1]
    shape[axis] = n
    w = (x - i0).astype(np.float32).reshape(shape)
    lo, hi = np.take(a, i0, axis=axis), np.take(a, i1, axis=axis)
    lo += w * (hi - lo)
    return lo


def _upsample(a: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    # the smallest axis last would save little; x, y, z order keeps the code plain
    for axis in (2, 1, 0):
        if a.shape[axis] != shape[axis]:
            a = _upsample_axis(a, shape[axis], axis)
    return a


def make_standin(key: str) -> Volume:
    """The deterministic stand-in for the paper's dataset ``key`` (engine, bonsai, bunny,
    orange), with its dims and bit depth."""
    spec = BY_KEY[key]
    rng = np.random.default_rng(_SEEDS[key])
    w, h, d = spec.dims
    full = (d, h, w)
    factor = max(1, math.ceil((w * h * d / _COARSE_VOXELS) ** (1.0 / 3.0)))
    coarse = tuple(max(2, math.ceil(n / factor)) for n in full)
    x, y, z = cell_centres(coarse)
    soft = 2.5 * 2.0 / max(coarse)  # the ramp spans ~2.5 coarse cells
    shape = _SHAPES[key](x, y, z, rng, soft).astype(np.float32)
    # material texture at a few coarse cells' scale, then per-voxel sensor noise
    texture = rng.standard_normal(tuple(max(2, n // 4) for n in coarse), dtype=np.float32)
    shape *= 1.0 + 0.08 * _upsample(texture, coarse)
    field_ = _upsample(shape, full)
    noise = rng.standard_normal(full, dtype=np.float32)
    field_ += 0.015 * noise
    field_ += 0.03  # a faint background, as in scans
    del noise
    top = 255.0 if spec.bits == 8 else 4095.0  # 16-bit CT data usually holds 12 bits
    dtype = np.uint8 if spec.bits == 8 else np.uint16
    np.clip(field_, 0.0, 1.0, out=field_)
    field_ *= top
    data = np.rint(field_, out=field_).astype(dtype)
    window = (0.0, 255.0) if spec.bits == 8 else (0.0, top)
    return Volume(data, window=window, name=f"standin:{key}",
                  metadata={"format": "synthetic", "seed": _SEEDS[key]})

