"""MRC / CCP4 maps (cryo-EM densities, .mrc .map .ccp4 .mrcs), read with the ``mrcfile`` package.

Values stay in the file's own units (int16 maps are held as uint16 plus an offset, as every
reader does; nothing is normalised), so a contour level from ChimeraX means the same here. The
axes are put in x, y, z order from the header's MAPC/MAPR/MAPS; the spacing is the voxel size
(Angstrom). The map's first look is windowed by its RMS (sigma) levels: from the mean to
SIGMA_WINDOW[1] sigma above it (within the data's range), where densities show above the
solvent's noise; the metadata keeps mean, rms and that window (``first_look_window``).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim
from ..volume import Volume
from ._common import make_volume, one_line, printable, regular_file
from ._modules import require

# the first look's window in sigma (RMS deviations) about the mean
SIGMA_WINDOW = (0.0, 5.0)
# MRC's MAPC / MAPR / MAPS values of the x, y and z axes
_AXES = (1, 2, 3)


def read_mrc(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open an MRC/CCP4 map (one volume; a stack of volumes is refused)."""
    path = Path(path)
    mrcfile = require("mrcfile", path, "an MRC map")
    info = regular_file(path)
    check_claim(path, info.st_size, "the MRC map")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # permissive: header oddities are reported below
            with mrcfile.open(path, mode="r", permissive=True) as mrc:
                if mrc.data is None:
                    raise VolumeFormatError(path, "not a readable MRC map (bad header or no data)")
                data = np.asarray(mrc.data)
                header = mrc.header
                order = [int(header.mapc), int(header.mapr), int(header.maps)]
                voxel = mrc.voxel_size
                spacing = [float(voxel.x), float(voxel.y), float(voxel.z)]
                labels = [printable(label.decode("latin-1").strip()) for label in
                          header.label[:int(header.nlabl)] if label.strip()]
                stack = mrc.is_volume_stack()
    except VolumeFormatError:
        raise
    except Exception as exc:  # mrcfile raises ValueError, OSError, struct errors ...
        raise VolumeFormatError(path, f"bad MRC map: {one_line(exc)}") from None
    if stack or data.ndim == 4:
        raise VolumeFormatError(path, f"an MRC stack of volumes (shape {data.shape}) is not one volume")
    if data.ndim == 2:
        data = data[None]
    if data.dtype.kind == "c":
        raise VolumeFormatError(path, f"complex MRC data ({data.dtype}) is not a density")
    if data.dtype == np.float16:
        data = data.astype(np.float32)
    if sorted(order) == list(_AXES) and order != list(_AXES):
        # data axes are (sections, rows, columns); put them in (z, y, x) order
        data = np.transpose(data, [2 - order.index(axis) for axis in (3, 2, 1)])
    if not all(np.isfinite(spacing)) or min(spacing) <= 0:
        spacing = [1.0, 1.0, 1.0]  # a map without a cell: one unit a voxel
    finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
    if finite.size == 0:
        raise VolumeFormatError(path, "the map holds no finite value")
    mean, rms = float(np.mean(finite, dtype=np.float64)), float(np.std(finite, dtype=np.float64))
    lo_value, hi_value = float(finite.min()), float(finite.max())
    window = None
    if rms > 0:
        lo = max(mean + SIGMA_WINDOW[0] * rms, lo_value)
        hi = min(mean + SIGMA_WINDOW[1] * rms, hi_value)
        window = (lo, hi) if hi > lo else None
    metadata: dict[str, Any] = {"mean": mean, "rms": rms}
    if window is not None:
        metadata["first_look_window"] = window
    if labels:
        metadata["labels"] = labels
    hints = dict(hints)
    if hints.get("window") is None:
        hints["window"] = window
    return make_volume(path, data, spacing, "mrc", hints, **metadata)
