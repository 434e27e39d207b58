"""What a file says about its volume, read without its voxels: ``read_header`` and ``info``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..limits import check_claim
from ..volume import Channel, Volume, box_extent
from ._common import make_volume, signed_shift, supported_dtype
from .voxels import VoxelLayout, read_voxels


@dataclass(frozen=True)
class VolumeHeader:
    """A volume's header: dims (W, H, D), the voxel type in the file, spacing (hints
    applied), the bytes of voxels it claims, and where they are for the shared raw path
    (``layouts``: one per data file, each holding the next slabs along z). ``channels``: one
    core.volume.Channel per channel of a multi-channel file (empty: one channel); its layout
    holds them interleaved (each voxel's channels together: its x row C * W values long) or,
    not ``interleaved``, one volume after another (its depth C * D)."""

    path: Path
    format: str
    dims: tuple[int, int, int]
    dtype: np.dtype
    spacing: tuple[float, float, float]
    claimed_bytes: int
    metadata: dict[str, Any] = field(default_factory=dict)
    layouts: tuple[VoxelLayout, ...] = ()
    channels: tuple[Channel, ...] = ()
    interleaved: bool = True

    @property
    def volume_dtype(self) -> np.dtype:
        """The type the Volume will hold (uint8, uint16 or float32)."""
        return supported_dtype(self.path, self.dtype)

    @property
    def value_offset(self) -> int:
        """What the Volume adds to signed 8/16-bit values to keep them unsigned."""
        return signed_shift(self.dtype)

    @property
    def extent(self) -> np.ndarray:
        return box_extent(self.dims, self.spacing)


def volume_from_header(header: VolumeHeader, hints: dict[str, Any]) -> Volume:
    """Read the voxels a header on the shared path describes, into its Volume."""
    assert header.layouts, f"{header.format} headers carry no voxel layout"
    if len(header.layouts) == 1:
        data = read_voxels(header.layouts[0])
        if header.channels:
            w, h, d = header.dims
            count = len(header.channels)
            data = (data.reshape(d, h, w, count) if header.interleaved
                    else np.moveaxis(data.reshape(count, d, h, w), 0, -1))
    else:  # several data files: one array, filled file by file
        check_claim(header.path, header.claimed_bytes, "the voxels of all data files")
        w, h, d = header.dims
        data = np.empty((d, h, w), dtype=header.dtype.newbyteorder("="))
        z = 0
        for layout in header.layouts:
            depth = layout.dims[2]
            data[z:z + depth] = read_voxels(layout)
            z += depth
    return make_volume(header.path, data, header.spacing, header.format, hints,
                       channels=header.channels or None, **header.metadata)
