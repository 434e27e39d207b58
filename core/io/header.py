"""What a file says about its volume, read without its voxels: ``read_header`` and ``info``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..volume import Volume, box_extent
from ._common import make_volume, signed_shift, supported_dtype
from .voxels import VoxelLayout, read_voxels


@dataclass(frozen=True)
class VolumeHeader:
    """A volume's header: dims (W, H, D), the voxel type in the file, spacing (hints
    applied), the bytes of voxels it claims, and where they are for the shared raw path."""

    path: Path
    format: str
    dims: tuple[int, int, int]
    dtype: np.dtype
    spacing: tuple[float, float, float]
    claimed_bytes: int
    metadata: dict[str, Any] = field(default_factory=dict)
    layout: VoxelLayout | None = None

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
    assert header.layout is not None, f"{header.format} headers carry no voxel layout"
    return make_volume(header.path, read_voxels(header.layout), header.spacing, header.format,
                       hints, **header.metadata)
