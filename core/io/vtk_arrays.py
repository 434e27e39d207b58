"""What the two VTK readers share (legacy .vtk in core/io/vtk.py, XML .vti in core/io/vti.py):
the file mapped read-only, the dims of a point or cell array, and the choice of the array to
read (the first one-component array, unless the hint ``array`` names one; an array of 2..8
components is a volume of as many channels, read where it is named or where no array has one
component)."""

from __future__ import annotations

import mmap
from dataclasses import dataclass
from pathlib import Path

from ..errors import VolumeFormatError
from ..volume import MAX_CHANNELS, Channel
from ._common import check_dims


def map_file(path: Path) -> mmap.mmap:
    try:
        with open(path, "rb") as fh:
            return mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except ValueError:
        raise VolumeFormatError(path, "empty file") from None
    except OSError as exc:
        raise VolumeFormatError(path, f"cannot read: {exc.strerror or exc}") from None


def grid_dims(path: Path, dims: list[int], cells: bool) -> tuple[int, int, int]:
    """(W, H, D) of the point or cell array over a grid of ``dims`` points."""
    return check_dims(path, [max(n - 1, 1) for n in dims] if cells else dims)


@dataclass
class VtkArray:
    name: str
    components: int
    cells: bool


def pick_array(path: Path, arrays: list[VtkArray], wanted: str | None) -> VtkArray | None:
    """The array to read among those seen so far, or None to keep looking."""
    for array in arrays:
        if wanted is not None and array.name == wanted:
            if not 1 <= array.components <= MAX_CHANNELS:
                raise VolumeFormatError(path, f"array {wanted!r} has {array.components} components, "
                                        f"not 1..{MAX_CHANNELS} channels per voxel")
            return array
        if wanted is None and array.components == 1:
            return array
    return None


def channel_array(arrays: list[VtkArray]) -> VtkArray | None:
    """The first array of 2..MAX_CHANNELS components: read where no array has one."""
    return next((a for a in arrays if 2 <= a.components <= MAX_CHANNELS), None)


def channels_of(array: VtkArray) -> tuple[Channel, ...] | None:
    """The channels of an array's components (None for one component)."""
    if array.components == 1:
        return None
    return tuple(Channel(f"{array.name} {i + 1}") for i in range(array.components))


def no_array(path: Path, arrays: list[VtkArray], wanted: str | None) -> VolumeFormatError:
    seen = ", ".join(f"{a.name!r} ({a.components} components)" for a in arrays) or "none"
    if wanted is not None:
        return VolumeFormatError(path, f"no array named {wanted!r}; the arrays are: {seen}")
    return VolumeFormatError(path, f"no one-component (scalar) array; the arrays are: {seen}")

