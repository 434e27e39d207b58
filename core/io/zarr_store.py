"""OME-Zarr multiscale images (NGFF 0.4 on Zarr v2, 0.5 on Zarr v3) as bricked volumes, read
with the ``zarr`` package through fsspec: from a folder or over HTTP(S).

The multiscale's datasets are the pyramid's levels (core/bricks.py), finest first; each level's
scale and translation (the dataset's, then the multiscale's own, as NGFF composes them) say
where its voxels lie: level L's factor is its scale over level 0's, its offset the shift of its
first voxel's edge, in level-0 voxels. Axes other than z, y, x (time, channel) are read at
index 0 (a VolRayWarning says so where they hold more). Nothing is read but metadata and the
overview (core.bricks.volume_of); the ray caster reads bricks as frames need them.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..bricks import Level, Pyramid, volume_of
from ..errors import VolRayWarning, VolumeFormatError
from ..volume import Volume

SPATIAL = ("z", "y", "x")
KEPT_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))
URL_SCHEMES = ("http://", "https://")
STORE_SUFFIXES = (".ome.zarr", ".zarr")  # how a store's folder is named (a name's suffix, not a format's)


def is_url(location: str) -> bool:
    """A location read over HTTP(S), never a path on this machine."""
    return location.startswith(URL_SCHEMES)


def is_ome_zarr(location: str) -> bool:
    """A URL, a folder named *.zarr, or a folder holding Zarr metadata (no zarr import)."""
    if is_url(location):
        return True
    path = Path(location)
    return path.is_dir() and (path.suffix.lower() == STORE_SUFFIXES[-1] or (path / "zarr.json").is_file()
                              or (path / ".zattrs").is_file())


class SpatialArray:
    """A level's array seen as (z, y, x): other axes at index 0, values cast to a kept dtype."""

    def __init__(self, array, axes: list[str], dtype: np.dtype, source: str) -> None:
        self.array = array
        self.source = source
        self.axes = axes
        self.dtype = dtype
        self.shape = tuple(int(array.shape[axes.index(a)]) for a in SPATIAL)

    def __getitem__(self, key: tuple[slice, slice, slice]) -> np.ndarray:
        selection = tuple(key[SPATIAL.index(a)] if a in SPATIAL else 0 for a in self.axes)
        try:
            block = np.asarray(self.array[selection])
        except Exception as exc:  # a store's, a codec's or the network's: this source's failure
            raise VolumeFormatError(self.source, f"reading {selection}: {_one_line(exc)}") from None
        order = [a for a in self.axes if a in SPATIAL]
        block = np.transpose(block, [order.index(a) for a in SPATIAL])
        return block.astype(self.dtype, copy=False)


def read_ome_zarr(location: str | os.PathLike, name: str | None = None) -> Volume:
    """The volume of an OME-Zarr multiscale image at ``location`` (a folder or an http(s) URL),
    its pyramid attached (core.bricks.attach); VolumeFormatError naming it where it is not one."""
    text = os.fspath(location)
    try:
        import zarr
    except ImportError:
        raise VolumeFormatError(text, "reading OME-Zarr needs the zarr package (pip install zarr)") from None
    try:
        group = zarr.open_group(text, mode="r")
        attrs = dict(group.attrs)
    except Exception as exc:  # zarr and fsspec raise many kinds: each is this location's failure
        raise VolumeFormatError(text, f"cannot open as Zarr: {_one_line(exc)}") from None
    multiscales = attrs.get("ome", attrs).get("multiscales")
    if not multiscales:
        raise VolumeFormatError(text, "no OME-Zarr 'multiscales' metadata in this Zarr group")
    multiscale = multiscales[0]
    axes = [a["name"] if isinstance(a, dict) else str(a) for a in multiscale.get("axes", ["z", "y", "x"])]
    if not set(SPATIAL) <= set(axes):
        raise VolumeFormatError(text, f"axes {axes}: a volume needs z, y and x")
    spatial = [axes.index(a) for a in SPATIAL]
    outer_scale, outer_shift = _transforms(text, multiscale.get("coordinateTransformations"), len(axes))
    arrays, scales, shifts = [], [], []
    for dataset in multiscale.get("datasets", []):
        try:
            array = group[dataset["path"]]
        except (KeyError, TypeError) as exc:
            raise VolumeFormatError(text, f"dataset {dataset.get('path')!r}: {_one_line(exc)}") from None
        scale, shift = _transforms(text, dataset.get("coordinateTransformations"), len(axes))
        arrays.append(array)
        scales.append((scale * outer_scale)[spatial][::-1])  # x, y, z
        shifts.append((shift * outer_scale + outer_shift)[spatial][::-1])
    if not arrays:
        raise VolumeFormatError(text, "the multiscale lists no datasets")
    dtype = np.dtype(arrays[0].dtype)
    kept = dtype.newbyteorder("=") if dtype.newbyteorder("=") in KEPT_DTYPES else np.dtype(np.float32)
    others = [a for a in axes if a not in SPATIAL and int(arrays[0].shape[axes.index(a)]) > 1]
    if others:
        warnings.warn(f"{text}: reading index 0 of axes {', '.join(others)}", VolRayWarning, stacklevel=3)
    levels = []
    for array, scale, shift in zip(arrays, scales, shifts, strict=True):
        factor = scale / scales[0]
        power = np.exp2(np.round(np.log2(factor)))
        if np.any(np.abs(factor - power) > 1e-6 * power):
            raise VolumeFormatError(text, f"level {len(levels)}'s scale is {factor.tolist()} times level 0's: "
                                    "bricked levels shrink by powers of two")
        factor = power
        # level L voxel 0's first edge, in level-0 voxel edges (translations are voxel centres)
        offset = (shift - scale / 2 - (shifts[0] - scales[0] / 2)) / scales[0]
        if np.any(np.abs(offset) > factor):
            raise VolumeFormatError(text, f"level {len(levels)} is shifted by {offset.tolist()} level-0 voxels: "
                                    "more than one of its own voxels from level 0")
        levels.append(Level(SpatialArray(array, axes, kept, text), tuple(float(f) for f in factor),
                            tuple(float(o) for o in offset)))
    label = name or Path(text.rstrip("/")).name or text
    try:
        pyramid = Pyramid(levels, label)
    except VolumeFormatError as exc:
        raise VolumeFormatError(text, str(exc)) from None
    try:
        return volume_of(pyramid, tuple(float(v) for v in scales[0]), {"format": "OME-Zarr"})
    except VolumeFormatError as exc:
        raise VolumeFormatError(text, str(exc)) from None


def _transforms(source: str, transforms, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(scale, translation) per axis of an NGFF coordinateTransformations list (identity: none)."""
    scale, shift = np.ones(count), np.zeros(count)
    for transform in transforms or []:
        kind = transform.get("type")
        values = transform.get(kind) if kind in ("scale", "translation") else None
        if values is None:
            if kind not in ("identity", None):
                raise VolumeFormatError(source, f"coordinate transformation {kind!r}: only scale and translation "
                                        "(inline values) are read")
            continue
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (count,) or not np.all(np.isfinite(values)) or (kind == "scale" and np.any(values <= 0)):
            raise VolumeFormatError(source, f"{kind} {values.tolist()}: {count} finite numbers expected"
                                    + (", all positive" if kind == "scale" else ""))
        if kind == "scale":
            scale = values
        else:
            shift = values
    return scale, shift


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
