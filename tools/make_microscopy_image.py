"""Renders the README's picture of a multi-channel microscopy volume. There is no multi-channel
microscopy data in ../shared/volumes, so the volume is synthetic, made here: a small tissue of
cells in three fluorescence channels (nuclei, cell membranes, filaments), written as an ImageJ
hyperstack with its channels' names and LUT colours (tifffile), rendered by the CLI, each
channel in its file's colour, and composited over black as fluorescence is shown.

Run: .venv/bin/python tools/make_microscopy_image.py [FOLDER]   (FOLDER keeps the hyperstack; default
a temporary folder)"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.output import over, write_image  # noqa: E402

SHAPE = (48, 160, 160)  # z, y, x voxels
SPACING_UM = (0.4, 0.4, 1.0)  # x, y, z: confocal voxels are deeper than wide
CELLS = 22
CELL_RADIUS = 8.0  # micrometres: how far a cell reaches from its centre
FILAMENTS = 60
CHANNELS = (("nuclei", (0.2, 0.45, 1.0)), ("membranes", (1.0, 0.2, 0.75)), ("filaments", (0.3, 1.0, 0.35)))
IMAGE = ROOT / "docs" / "images" / "microscopy-channels.png"
SIZE = (520, 400)
# the README's command, less the file names this script chooses
# fluorescence composes additively: each channel emits its light and absorbs none (weighted
# down, as nothing absorbs it: the dense middle would saturate at full emission)
ADDITIVE_WEIGHT = "0.2"
RENDER_OPTIONS = ("--shading", "none",
                  *(arg for channel in ("1", "2", "3")
                    for arg in ("--channel-blend", channel, "additive", "--channel-weight", channel, ADDITIVE_WEIGHT)),
                  "--samples", "512", "--rays", "2", "--size", *map(str, SIZE))


def _blurred(grid: np.ndarray, sigma: float) -> np.ndarray:
    """``grid`` convolved with a Gaussian of ``sigma`` voxels (periodic, through the FFT)."""
    frequencies = np.meshgrid(*(np.fft.fftfreq(n) for n in grid.shape), indexing="ij", sparse=True)
    kernel = np.exp(-2.0 * (np.pi * sigma) ** 2 * sum(f**2 for f in frequencies))
    return np.fft.ifftn(np.fft.fftn(grid) * kernel).real


def make_cells(rng: np.random.Generator) -> np.ndarray:
    """(z, y, x, 3) float32 fields in 0..1: nuclei (textured ellipsoids), the membranes between
    cells (the Voronoi faces around the cells' centres) and filaments (smooth random fibres)."""
    nz, ny, nx = SHAPE
    z, y, x = np.meshgrid(np.arange(nz) * SPACING_UM[2], np.arange(ny) * SPACING_UM[1],
                          np.arange(nx) * SPACING_UM[0], indexing="ij", sparse=True)
    size = np.array([nz * SPACING_UM[2], ny * SPACING_UM[1], nx * SPACING_UM[0]])
    centres = rng.uniform(0.12, 0.88, (CELLS, 3)) * size
    centres[:, 0] = rng.uniform(0.35, 0.65, CELLS) * size[0]  # one layer of cells
    distances = np.stack([np.sqrt((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) for c in centres])
    ordered = np.sort(distances, axis=0)
    # the cells: within CELL_RADIUS of their centre, a rounded edge where no other cell is
    tissue = np.clip((CELL_RADIUS - ordered[0]) / 1.5, 0.0, 1.0)
    # membranes: where the nearest two centres are about as near, and round the tissue's edge
    membranes = np.maximum(np.exp(-(((ordered[1] - ordered[0]) / 0.5) ** 2)) * tissue,
                           np.exp(-(((ordered[0] - CELL_RADIUS + 0.75) / 0.6) ** 2)) * (ordered[1] - ordered[0] > 0.5))
    # nuclei: a ball around each centre, its chromatin a blurred noise
    radii = rng.uniform(3.5, 4.5, CELLS)
    nearest = np.argmin(distances, axis=0)
    inside = np.clip(1.6 * (1.0 - ordered[0] / radii[nearest]), 0.0, 1.0)
    chromatin = _blurred(rng.random(SHAPE), 1.2)
    chromatin = (chromatin - chromatin.min()) / np.ptp(chromatin)
    nuclei = inside * (0.45 + 0.9 * chromatin)
    # filaments: points along smooth random curves, splatted and blurred into fibres
    points = []
    for _ in range(FILAMENTS):
        start = rng.uniform(0.05, 0.95, 3) * size
        start[0] = rng.uniform(0.3, 0.7) * size[0]
        heading = rng.normal(size=3) * np.array([0.15, 1.0, 1.0])
        for _ in range(400):
            heading = heading / np.linalg.norm(heading) + rng.normal(scale=0.08, size=3) * np.array([0.3, 1.0, 1.0])
            start = start + 0.15 * heading / np.linalg.norm(heading)
            points.append(start)
    index = np.round(np.array(points) / np.array([SPACING_UM[2], SPACING_UM[1], SPACING_UM[0]])).astype(int)
    keep = np.all((index >= 0) & (index < np.array(SHAPE)), axis=1)
    fibres = np.zeros(SHAPE)
    np.add.at(fibres, tuple(index[keep].T), 1.0)
    fibres = _blurred(fibres, 0.9) * tissue * (nuclei < 0.05)
    fields = [nuclei, 0.8 * membranes, fibres / np.percentile(fibres[fibres > 1e-3], 99)]
    noise = [0.02 * _blurred(rng.random(SHAPE), 0.7) for _ in fields]  # the camera's background
    return np.stack([np.clip(f + n, 0.0, 1.0) for f, n in zip(fields, noise, strict=True)], axis=-1).astype(np.float32)


def write_hyperstack(path: Path, fields: np.ndarray) -> Path:
    """``fields`` as a 16-bit ImageJ hyperstack (ZCYX) with its channels' names and LUTs."""
    import tifffile

    luts = []
    for _, colour in CHANNELS:
        luts.append((np.outer(colour, np.arange(256)) + 0.5).astype(np.uint8))
    data = np.moveaxis((fields * 65535).astype(np.uint16), -1, 1)
    tifffile.imwrite(path, data, imagej=True, resolution=(1 / SPACING_UM[0], 1 / SPACING_UM[1]),
                     metadata={"axes": "ZCYX", "spacing": SPACING_UM[2], "unit": "um", "LUTs": luts,
                               "Labels": [name for name, _ in CHANNELS] * SHAPE[0]})
    return path


def main(argv: list[str]) -> int:
    folder = Path(argv[0]) if argv else Path(tempfile.mkdtemp(prefix="volray-cells-"))
    folder.mkdir(parents=True, exist_ok=True)
    stack = write_hyperstack(folder / "cells.tif", make_cells(np.random.default_rng(20)))
    frame = folder / "cells.npy"
    command = [sys.executable, "-m", "core", "render", "--volume", str(stack), *RENDER_OPTIONS, "--out", str(frame)]
    print(" ".join(command[1:]))
    subprocess.run(command, cwd=ROOT, check=True)
    print(write_image(IMAGE, over(np.load(frame), np.array([0.0, 0.0, 0.0, 1.0]))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
