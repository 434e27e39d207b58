"""One small file (or folder) of every format VolRay reads, each written by the format's own
library where it has one (pynrrd, tifffile, pydicom, nibabel, OpenImageIO, openvdb; VolRay's own
writers for PVM and MetaImage; tests/vtk_files.py for VTK). Runs in the development
environment, before the bpy-only run imports them; nothing here is committed as data."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

# (D, H, W): a blob off-centre in x, y and z, so that a render is not blank and a flip shows
DIMS = (24, 20, 16)  # W, H, D


def blob(dtype: str = "uint8") -> np.ndarray:
    w, h, d = DIMS
    z, y, x = np.meshgrid(np.linspace(0, 1, d), np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    field = np.exp(-((x - 0.65) ** 2 + (y - 0.4) ** 2 + (z - 0.55) ** 2) / 0.05)
    return (field * (250 if dtype == "uint8" else 4000)).astype(dtype)


def write_every_format(root: Path) -> list[dict[str, Any]]:
    """The cases: name, the path to import (a file or a folder) and the import options."""
    import nibabel
    import nrrd
    import tifffile
    from vtk_files import write_legacy, write_vti

    from core.io.vdb import find_openvdb
    from tests.writers import write_metaimage, write_pvm

    root.mkdir(parents=True, exist_ok=True)
    data, wide = blob(), blob("uint16")
    w, h, d = DIMS
    cases: list[dict[str, Any]] = []

    def case(name: str, path: Path, browser: dict[str, Any] | None = None, **options: Any) -> None:
        """browser: what the file browser hands over besides ``path`` (a selection in the folder,
        Whole Folder); options: the import options, which are also open_volume's hints."""
        cases.append({"name": name, "path": str(path), "browser": browser or {}, "options": options})

    data.tofile(root / "blob.raw")
    case("raw", root / "blob.raw", dims=[w, h, d], dtype="uint8")
    write_pvm(root / "blob.pvm", data, spacing=(1, 1, 1.5))
    case("pvm", root / "blob.pvm")
    nrrd.write(str(root / "blob.nrrd"), wide, {"encoding": "gzip", "spacings": [1, 1, 1.5]}, index_order="C")
    case("nrrd", root / "blob.nrrd")
    # multi-file NRRD: a slice per file (a printf pattern), each written as a detached pynrrd file
    parts = root / "nrrd-slices"
    parts.mkdir()
    for k, plane in enumerate(wide):
        nrrd.write(str(parts / f"slice{k:03d}.nhdr"), plane[np.newaxis], {"encoding": "raw", "endian": "little"},
                   detached_header=True, index_order="C")
    (parts / "blob.nhdr").write_text(
        f"NRRD0004\ntype: uint16\ndimension: 3\nsizes: {w} {h} {d}\nendian: little\nencoding: raw\n"
        f"spacings: 1 1 1.5\ndata file: slice%03d.raw 0 {d - 1} 1 2\n")
    case("nrrd-multi-file", parts / "blob.nhdr")
    write_metaimage(root / "blob.mha", wide, spacing=(1, 1, 1.5), compressed=True)
    case("metaimage", root / "blob.mha")
    tifffile.imwrite(root / "blob.tif", wide)
    case("tiff", root / "blob.tif")
    slices = root / "tiff-slices"
    slices.mkdir()
    for k in range(d):
        tifffile.imwrite(slices / f"slice{k}.tif", data[k])
    case("tiff-folder", slices)
    _png_slices(root / "png-slices", data)
    case("png-folder", root / "png-slices")
    _dicom_series(root / "dicom", wide)
    case("dicom-folder", root / "dicom")
    # one slice selected, Whole Folder on: the series, once
    case("dicom-whole-folder", root / "dicom", browser={"select": ["IM0003", "IM0004"], "whole_folder": True})
    image = nibabel.Nifti1Image(wide.transpose(2, 1, 0), np.diag([1.0, 1.0, 1.5, 1.0]))
    image.header.set_xyzt_units("mm")
    nibabel.save(image, root / "blob.nii.gz")
    case("nifti", root / "blob.nii.gz")
    write_legacy(root / "blob.vtk", {"density": data}, spacing=(1, 1, 1.5), binary=True)
    case("vtk", root / "blob.vtk")
    write_vti(root / "blob.vti", {"density": wide}, spacing=(1, 1, 1.5), compressor="zlib")
    case("vti", root / "blob.vti")
    vdb = find_openvdb()
    if vdb is None:
        raise RuntimeError("openvdb (bpy's) is not importable in the development environment")
    grid = vdb.FloatGrid()
    grid.copyFromArray(np.ascontiguousarray(data.transpose(2, 1, 0), np.float32) / 250 + 0.01)
    grid.name = "density"
    vdb.write(str(root / "blob.vdb"), grids=[grid])
    case("vdb", root / "blob.vdb")
    return cases


def _png_slices(folder: Path, data: np.ndarray) -> None:
    import OpenImageIO as oiio  # noqa: N813 (its documented name)

    folder.mkdir()
    for k, img in enumerate(data):
        path = str(folder / f"img{k:03d}.png")
        out = oiio.ImageOutput.create(path)
        assert out.open(path, oiio.ImageSpec(img.shape[1], img.shape[0], 1, "uint8"))
        assert out.write_image(img[..., None])
        out.close()


def _dicom_series(folder: Path, data: np.ndarray) -> None:
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir()
    series = generate_uid()
    for k, img in enumerate(data):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID, ds.SeriesInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID, series
        ds.Modality = "CT"
        ds.Rows, ds.Columns = img.shape
        ds.PixelSpacing = [1.0, 1.0]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [0, 0, 1.5 * k]
        ds.InstanceNumber = k + 1
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit, ds.PixelRepresentation = 15, 0
        ds.PixelData = img.astype("<u2").tobytes()
        ds.save_as(folder / f"IM{k:04d}", enforce_file_format=True)  # no suffix, as scanners write them
