"""One entry point that opens every volume a user can bring: ``open_volume(path, **hints)``."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import VolumeFormatError
from ..volume import Volume
from .raw import read_raw

__all__ = ["open_volume", "read_raw"]


def open_volume(path: str | os.PathLike, **hints) -> Volume:
    """Open ``path`` (or ``builtin:NAME``) as a :class:`Volume`.

    hints: ``dims`` (W, H, D), ``dtype``, ``byte_order``, ``spacing``, ``window`` for raw data;
    ``spacing`` and ``window`` override what a file states.
    """
    text = os.fspath(path)
    if text.startswith("builtin:"):
        from ..builtin import builtin_volume

        return builtin_volume(text[len("builtin:"):], dims=hints.get("dims"))
    path = Path(text)
    if not path.exists():
        raise VolumeFormatError(path, "no such file or folder")
    if hints.get("dims") is not None:
        allowed = {"dims", "dtype", "byte_order", "spacing", "window", "offset"}
        return read_raw(path, **{k: v for k, v in hints.items() if k in allowed and v is not None})
    raise VolumeFormatError(
        path, "unknown volume format; for a raw file give dims (--dims W H D) and dtype"
    )
