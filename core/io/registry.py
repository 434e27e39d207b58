"""The table of volume formats: which reader opens which file, by suffix or first bytes.

One row per format; adding a format is adding a row (and its module). Readers are imported
on use, so each pulls in only the libraries its format needs. ``open_volume``,
``read_header``, ``sniff_format`` and ``SUFFIXES`` (the file browser's filter) all read it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import VolumeFormatError

HEAD_BYTES = 512  # the first bytes read to recognise a format by its magic


@dataclass(frozen=True)
class Reader:
    """A format: its name, suffixes, magic bytes (at ``magic_at``), and the functions of
    ``core.io.<module>`` that read a volume (``read``) and its header alone (``header``;
    without one, ``read_header`` reads the volume and describes it)."""

    name: str
    title: str  # for messages: "NRRD", "MetaImage"
    suffixes: tuple[str, ...]
    module: str
    read: str
    header: str | None = None
    magic: tuple[bytes, ...] = ()
    magic_at: int = 0
    # a function of the module, (path, head) -> bool, where fixed bytes do not tell (a
    # compressed file, a magic at two places)
    sniff: str | None = None

    def matches(self, head: bytes) -> bool:
        return any(head[self.magic_at:self.magic_at + len(m)] == m for m in self.magic)

    def function(self, path: Path, name: str) -> Callable[..., Any]:
        """``core.io.<module>.<name>``, imported now."""
        try:
            module = importlib.import_module(f"{__package__}.{self.module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{self.module}":
                raise
            raise VolumeFormatError(path, f"this VolRay has no {self.title} reader "
                                    f"(core/io/{self.module}.py)") from None
        return getattr(module, name)


READERS: tuple[Reader, ...] = (
    Reader("pvm", "PVM", (".pvm",), "pvm", "read_pvm", "read_pvm_header",
           (b"DDS v3d\n", b"DDS v3e\n", b"PVM\n", b"PVM2\n", b"PVM3\n")),
    Reader("nrrd", "NRRD", (".nrrd", ".nhdr"), "nrrd", "read_nrrd", "read_nrrd_header",
           (b"NRRD000",)),
    Reader("metaimage", "MetaImage", (".mhd", ".mha"), "metaimage", "read_metaimage",
           "read_metaimage_header", (b"ObjectType", b"NDims")),
    Reader("nifti", "NIfTI", (".nii", ".nii.gz"), "nifti", "read_nifti", sniff="sniff"),
    Reader("vtk", "VTK", (".vtk",), "vtk", "read_vtk", magic=(b"# vtk DataFile",)),
    Reader("vti", "VTK ImageData", (".vti",), "vti", "read_vti", magic=(b"<VTKFile",)),
    Reader("tiff", "TIFF", (".tif", ".tiff"), "stack", "read_tiff", "read_tiff_header",
           (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+")),
    Reader("stack", "PNG", (".png",), "stack", "read_stack", "read_stack_header",
           (b"\x89PNG\r\n\x1a\n",)),
    Reader("dicom", "DICOM", (".dcm", ".ima"), "dicom", "read_dicom", "read_dicom_header",
           (b"DICM",), magic_at=128),
    Reader("mrc", "MRC/CCP4", (".mrc", ".map", ".ccp4", ".mrcs"), "mrc", "read_mrc",
           magic=(b"MAP ",), magic_at=208),
    Reader("vdb", "OpenVDB", (".vdb",), "vdb", "read_vdb", "read_vdb_header",
           (b" BDV\0\0\0\0",)),  # the int64 0x56444220, little-endian
    # raw last: it has no magic, and is also the fallback for any file given dims
    Reader("raw", "raw", (".raw", ".dat", ".bin", ".img", ".vol"), "sidecar", "read_raw_auto",
           "read_raw_auto_header"),
)
BY_NAME = {r.name: r for r in READERS}
RAW = BY_NAME["raw"]
SUFFIXES = tuple(s for r in READERS for s in r.suffixes)  # what a file browser should offer


def by_suffix(path: Path) -> Reader | None:
    """The reader for the longest suffix the file name ends with (.nii.gz before .gz)."""
    name = path.name.lower()
    found = [(len(s), r) for r in READERS for s in r.suffixes if name.endswith(s)]
    return max(found, key=lambda item: item[0])[1] if found else None


def by_magic(head: bytes) -> Reader | None:
    """The reader whose magic bytes ``head`` (a file's first HEAD_BYTES) starts with."""
    return next((r for r in READERS if r.magic and r.matches(head)), None)


def by_sniffing(path: Path, head: bytes) -> Reader | None:
    """The reader whose ``sniff`` function recognises the file."""
    return next((r for r in READERS if r.sniff and r.function(path, r.sniff)(path, head)), None)

