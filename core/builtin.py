"""Built-in analytic volumes, so the renderer and its tests need no data files."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import SettingsError
from .limits import check_claim
from .volume import Volume

MAX_DIMS = 1024
# while a volume is computed: a few float64 temporaries of the full grid (tori's are the most)
WORK_BYTES_PER_VOXEL = 4 * 8


def _grid(dims: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel-centre coordinates in [-1, 1] per axis, arrays broadcast to (nz, ny, nx)."""
    w, h, d = dims
    x = np.linspace(-1.0, 1.0, w)[None, None, :]
    y = np.linspace(-1.0, 1.0, h)[None, :, None]
    z = np.linspace(-1.0, 1.0, d)[:, None, None]
    return x, y, z


def marschner_lobb(dims: tuple[int, int, int] = (41, 41, 41), fm: float = 6.0,
                   alpha: float = 0.25) -> np.ndarray:
    """The Marschner-Lobb test signal (1994), values in [0, 1]: the standard test of
    reconstruction quality, most of its energy near the Nyquist rate of a 41^3 grid."""
    x, y, z = _grid(dims)
    r = np.sqrt(x * x + y * y)
    rho_r = np.cos(2.0 * np.pi * fm * np.cos(np.pi * r / 2.0))
    rho = (1.0 - np.sin(np.pi * z / 2.0) + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))
    return rho.astype(np.float32)


def sphere(dims: tuple[int, int, int] = (64, 64, 64)) -> np.ndarray:
    """A smooth radial ramp: 1 at the centre, 0 at radius 1 and beyond."""
    x, y, z = _grid(dims)
    return np.clip(1.0 - np.sqrt(x * x + y * y + z * z), 0.0, 1.0).astype(np.float32)


def tori(dims: tuple[int, int, int] = (96, 96, 96)) -> np.ndarray:
    """Two interlocked tori with soft walls: a shape whose orientation is easy to read."""
    x, y, z = _grid(dims)
    a = np.sqrt((np.sqrt(x * x + y * y) - 0.5) ** 2 + z * z)
    b = np.sqrt((np.sqrt((x - 0.5) ** 2 + z * z) - 0.5) ** 2 + y * y)
    return np.clip(1.0 - np.minimum(a, b) / 0.25, 0.0, 1.0).astype(np.float32)


BUILTINS: dict[str, tuple[Callable[..., np.ndarray], tuple[int, int, int]]] = {
    "marschner-lobb": (marschner_lobb, (41, 41, 41)),
    "sphere": (sphere, (64, 64, 64)),
    "tori": (tori, (96, 96, 96)),
}


def builtin_volume(name: str, dims: tuple[int, int, int] | None = None) -> Volume:
    """A built-in volume by name, optionally at other dims (W, H, D)."""
    if name not in BUILTINS:
        raise SettingsError(f"unknown built-in volume {name!r}; choose one of {', '.join(BUILTINS)}")
    make, default_dims = BUILTINS[name]
    dims = tuple(int(v) for v in (dims or default_dims))
    if len(dims) != 3 or min(dims) < 2 or max(dims) > MAX_DIMS:
        raise SettingsError(f"built-in dims must be three integers in 2..{MAX_DIMS}, got {dims}")
    check_claim(f"builtin:{name}", int(np.prod(dims, dtype=np.int64)) * WORK_BYTES_PER_VOXEL,
                f"computing {dims[0]}x{dims[1]}x{dims[2]} voxels")
    return Volume(make(dims), window=(0.0, 1.0), name=f"builtin:{name}",
                  metadata={"format": "builtin", "builtin": name})
