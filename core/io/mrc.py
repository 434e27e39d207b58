"""MRC / CCP4 maps (cryo-EM densities, .mrc .map .ccp4 .mrcs), read with the ``mrcfile`` package.

Values stay in the file's own units (int16 maps are held as uint16 plus an offset, as every
reader does; nothing is normalised), so a contour level from ChimeraX means the same here. The
axes are put in x, y, z order from the header's MAPC/MAPR/MAPS; the spacing is the voxel size
(Angstrom). The map's first look is windowed by its RMS (sigma) levels: from the mean to
SIGMA_WINDOW[1] sigma above it (within the data's range), where densities show above the
solvent's noise; the metadata keeps mean, rms and that window (``first_look_window``).

A stack of volumes (space group 401 and up: nz / mz volumes, mrcfile's 4D data) is a time
series: :func:`time_points` counts its volumes from the header, and the hint ``time_index``
(default 0) picks the one read; an uncompressed stack is memory-mapped, so only that volume's
bytes are read and claimed.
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
from ._common import make_volume, one_line, printable, regular_file, time_point
from ._modules import require

# the first look's window in sigma (RMS deviations) about the mean
SIGMA_WINDOW = (0.0, 5.0)
# MRC's MAPC / MAPR / MAPS values of the x, y and z axes
_AXES = (1, 2, 3)
# space groups of a stack of volumes (MRC2014: 401..630; 0 is a stack of images)
_VOLUME_STACK_GROUPS = range(401, 631)
_COMPRESSED = (".gz", ".bz2")


def time_points(path: str | os.PathLike) -> int:
    """The volumes of an MRC stack of volumes (nz / mz), from its header alone; 1 for one volume."""
    path = Path(path)
    mrcfile = require("mrcfile", path, "an MRC map")
    regular_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with mrcfile.open(path, mode="r", permissive=True, header_only=True) as mrc:
                header = mrc.header
                group, nz, mz = int(header.ispg), int(header.nz), int(header.mz)
    except Exception as exc:  # mrcfile raises ValueError, OSError, struct errors ...
        raise VolumeFormatError(path, f"bad MRC map: {one_line(exc)}") from None
    return nz // mz if group in _VOLUME_STACK_GROUPS and 0 < mz < nz and nz % mz == 0 else 1


def read_mrc(path: str | os.PathLike, **hints: Any) -> Volume:
    """Open an MRC/CCP4 map: one volume, or of a stack of volumes the one ``time_index`` names."""
    path = Path(path)
    mrcfile = require("mrcfile", path, "an MRC map")
    info = regular_file(path)
    points = time_points(path)
    check_claim(path, info.st_size // points, "the MRC map" if points == 1 else "one volume of the MRC stack")
    # an uncompressed stack is mapped: only the volume asked for is read
    opener = mrcfile.mmap if points > 1 and not path.name.lower().endswith(_COMPRESSED) else mrcfile.open
    meta: dict[str, Any] = {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # permissive: header oddities are reported below
            with opener(path, mode="r", permissive=True) as mrc:
                if mrc.data is None:
                    raise VolumeFormatError(path, "not a readable MRC map (bad header or no data)")
                data = mrc.data
                if points > 1 and data.ndim == 4:
                    index = time_point(path, hints.get("time_index", 0), data.shape[0])
                    meta.update(time_index=index, time_points=int(data.shape[0]))
                    data = data[index]
                data = np.array(data)  # off the file, which closes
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
    if data.ndim == 4 or (stack and not meta):
        raise VolumeFormatError(path, f"an MRC stack of volumes (shape {data.shape}) whose header does not "
                                "say how many volumes it holds (nz / mz)")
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
    metadata: dict[str, Any] = {"mean": mean, "rms": rms, **meta}
    if window is not None:
        metadata["first_look_window"] = window
    if labels:
        metadata["labels"] = labels
    hints = dict(hints)
    if hints.get("window") is None:
        hints["window"] = window
    return make_volume(path, data, spacing, "mrc", hints, **metadata)
