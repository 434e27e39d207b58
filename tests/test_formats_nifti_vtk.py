"""NIfTI (core/io/nifti.py) and VTK image data (core/io/vtk.py, vti.py): dims, dtype, spacing, values and
orientation through open_volume, one VolumeFormatError for bad input, memory maps, and the
memory budget. NIfTI files are written by nibabel; VTK files by VTK's writers where ``vtk`` is
installed, else by tests/vtk_files.py."""

from __future__ import annotations

import gzip
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from vtk_files import write_legacy, write_vti

from core.errors import VolumeFormatError
from core.io import SUFFIXES, open_volume, sniff_format
from core.limits import memory_budget_of

try:
    import nibabel as nib
except ImportError:  # requirements.txt has it; the VTK tests run without it
    nib = None
needs_nibabel = pytest.mark.skipif(nib is None, reason="nibabel (requirements.txt) is not installed")

# (D, H, W) voxels whose values tell every axis apart
RAMP = (np.arange(5)[:, None, None] * 100 + np.arange(6)[None, :, None] * 10
        + np.arange(7)[None, None, :]).astype(np.int16) - 60
FUZZ = settings(max_examples=120, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_names = itertools.count()


def memory_mapped(data: np.ndarray) -> bool:
    while data is not None:
        if isinstance(data, np.memmap):
            return True
        data = data.base
    return False


def save_nifti(path: Path, storage: np.ndarray, affine=None, unit="mm", version=1, **header) -> Path:
    """``storage`` indexed (i, j, k[, t]) as nibabel and the file hold it (i fastest on disk)."""
    kind = nib.Nifti1Image if version == 1 else nib.Nifti2Image
    image = kind(storage, np.diag([1.0, 1.0, 1.0, 1.0]) if affine is None else affine)
    image.header.set_xyzt_units(unit)
    for key, value in header.items():
        image.header[key] = value
    nib.save(image, path)
    return path


def as_stored(volume) -> np.ndarray:
    return volume.data.astype(np.float64) - volume.value_offset


# ------------------------------------------------------------------------------------ NIfTI


@needs_nibabel
@pytest.mark.parametrize("name", ["a.nii", "a.nii.gz"])
@pytest.mark.parametrize("dtype", ["uint8", "int16", "uint16", "float32", "float64", "int32"])
def test_nifti_round_trip(tmp_path, name, dtype):
    storage = RAMP.transpose(2, 1, 0).astype(dtype)  # (i, j, k) = (x, y, z)
    path = save_nifti(tmp_path / name, storage, np.diag([0.5, 0.75, 2.0, 1.0]))
    volume = open_volume(path)
    assert volume.dims == (7, 6, 5)
    assert volume.spacing == (0.5, 0.75, 2.0)
    assert volume.data.dtype == {"uint8": np.uint8, "int16": np.uint16, "uint16": np.uint16}.get(dtype, np.float32)
    np.testing.assert_array_equal(as_stored(volume), RAMP.astype(dtype))
    meta = volume.metadata
    assert (meta["format"], meta["unit"], meta["file_unit"], meta["box_axes"]) == ("nifti", "mm", "mm", "RAS")
    assert meta["compressed"] == name.endswith(".gz")
    if dtype in ("uint8", "uint16", "float32") and not name.endswith(".gz"):
        assert memory_mapped(volume.data)


@needs_nibabel
def test_nifti_orientation_flips_and_permutes_onto_ras(tmp_path):
    storage = RAMP.transpose(2, 1, 0).astype(np.float32)  # i, j, k of sizes 7, 6, 5
    # i runs towards the left (R flipped), j is superior, k is posterior: storage axes "LSP"
    affine = np.array([[-2.0, 0, 0, 0], [0, 0, -4.0, 0], [0, 3.0, 0, 0], [0, 0, 0, 1]])
    volume = open_volume(save_nifti(tmp_path / "lsp.nii", storage, affine))
    assert volume.metadata["storage_axes"] == "LSP"
    # box x = R (from -i: size 7, 2 mm), y = A (from -k: size 5, 4 mm), z = S (from j: 6, 3 mm)
    assert volume.dims == (7, 5, 6)
    assert volume.spacing == (2.0, 4.0, 3.0)
    ras = storage[::-1, :, ::-1].transpose(0, 2, 1)  # (R, A, S)
    np.testing.assert_array_equal(volume.data, ras.transpose(2, 1, 0))
    assert memory_mapped(volume.data)  # flips and transposes are views


@needs_nibabel
def test_nifti_without_orientation_keeps_storage_order(tmp_path):
    storage = RAMP.transpose(2, 1, 0).astype(np.float32)
    image = nib.Nifti1Image(storage, None)  # no affine: sform_code and qform_code stay 0
    image.header.set_zooms((2.0, 3.0, 4.0))
    nib.save(image, tmp_path / "plain.nii")
    assert (int(image.header["sform_code"]), int(image.header["qform_code"])) == (0, 0)
    volume = open_volume(tmp_path / "plain.nii")
    assert volume.metadata["box_axes"] == "storage" and "affine" not in volume.metadata
    assert volume.spacing == (2.0, 3.0, 4.0)
    np.testing.assert_array_equal(volume.data, RAMP)  # not flipped in x as Analyze would be


@needs_nibabel
def test_nifti_units_scaling_and_version_2(tmp_path):
    storage = RAMP.transpose(2, 1, 0).astype(np.int16)
    path = save_nifti(tmp_path / "m.nii", storage, np.diag([0.001, 0.002, 0.003, 1]), unit="meter", version=2)
    volume = open_volume(path)
    assert volume.spacing == pytest.approx((1.0, 2.0, 3.0))
    assert (volume.metadata["file_unit"], volume.metadata["nifti_version"]) == ("meter", 2)
    image = nib.Nifti1Image(storage, np.diag([1.0, 1, 1, 1]))
    image.header.set_slope_inter(0.5, -10)
    image.header.set_xyzt_units("micron")
    nib.save(image, tmp_path / "scaled.nii")
    volume = open_volume(tmp_path / "scaled.nii")
    assert volume.data.dtype == np.float32 and volume.spacing == pytest.approx((1e-3,) * 3)
    np.testing.assert_allclose(volume.data, RAMP * 0.5 - 10)
    assert (volume.metadata["rescale_slope"], volume.metadata["rescale_intercept"]) == (0.5, -10)
    assert volume.window == pytest.approx((RAMP.min() * 0.5 - 10, RAMP.max() * 0.5 - 10))


@needs_nibabel
@pytest.mark.parametrize("name", ["t.nii", "t.nii.gz"])
def test_nifti_4d_reads_one_time_point(tmp_path, name):
    frames = np.stack([RAMP.transpose(2, 1, 0) + 1000 * t for t in range(3)], axis=-1).astype(np.float32)
    path = save_nifti(tmp_path / name, frames)
    np.testing.assert_array_equal(open_volume(path).data, RAMP)
    volume = open_volume(path, time_index=2)
    np.testing.assert_array_equal(volume.data, RAMP + 2000)
    assert (volume.metadata["time_index"], volume.metadata["time_points"]) == (2, 3)
    with pytest.raises(VolumeFormatError, match=r"time_index 3 is out of range.*3 time points"):
        open_volume(path, time_index=3)


@needs_nibabel
def test_nifti_is_found_by_its_bytes_and_offered_by_the_browser(tmp_path):
    storage = RAMP.transpose(2, 1, 0).astype(np.uint8)
    save_nifti(tmp_path / "a.nii", storage)
    save_nifti(tmp_path / "b.nii.gz", storage)
    (tmp_path / "plain").write_bytes((tmp_path / "a.nii").read_bytes())
    (tmp_path / "zipped.gz").write_bytes((tmp_path / "b.nii.gz").read_bytes())
    assert sniff_format(tmp_path / "plain") == sniff_format(tmp_path / "zipped.gz") == "nifti"
    np.testing.assert_array_equal(open_volume(tmp_path / "zipped.gz").data, RAMP.astype(np.uint8))
    assert {".nii", ".nii.gz", ".vtk", ".vti"} <= set(SUFFIXES)


@needs_nibabel
def test_nifti_bad_input(tmp_path):
    storage = RAMP.transpose(2, 1, 0).astype(np.float32)
    good = save_nifti(tmp_path / "good.nii", storage).read_bytes()
    cases = {
        "truncated.nii": (good[:-100], "truncated"),
        "short.nii": (good[:200], "NIfTI"),
        "magic.nii": (good[:344] + b"xx1\0" + good[348:], "magic"),
        "gz.nii.gz": (gzip.compress(good)[:-60], "gzip|truncated"),
    }
    for name, (blob, words) in cases.items():
        (tmp_path / name).write_bytes(blob)
        with pytest.raises(VolumeFormatError, match=words) as caught:
            open_volume(tmp_path / name)
        assert name in str(caught.value)
    complex_path = tmp_path / "complex.nii"
    nib.save(nib.Nifti1Image(storage.astype(np.complex64), np.eye(4)), complex_path)
    with pytest.raises(VolumeFormatError, match="not a scalar type"):
        open_volume(complex_path)
    five = save_nifti(tmp_path / "five.nii", np.zeros((3, 3, 3, 1, 9), np.float32))
    with pytest.raises(VolumeFormatError, match="not a volume of 1..8 channels"):
        open_volume(five)
    # a vector axis over time: its channels at the time point
    assert open_volume(save_nifti(tmp_path / "vt.nii", np.zeros((3, 3, 3, 2, 2), np.float32))).channel_count == 2
    with pytest.raises(VolumeFormatError, match="pixdim"):
        open_volume(save_nifti(tmp_path / "zero.nii", storage, np.diag([1.0, 1.0, 1.0, 1.0]), pixdim=[1, 0, 1, 1, 1, 1, 1, 1]))


@needs_nibabel
def test_the_cli_reads_nifti_and_vtk(tmp_path, capsys):
    from core.cli import main

    save_nifti(tmp_path / "a.nii.gz", RAMP.transpose(2, 1, 0).astype(np.uint8), np.diag([0.5, 0.75, 2.0, 1.0]))
    write_vti(tmp_path / "b.vti", {"density": RAMP}, compressor="zlib")
    for name in ("a.nii.gz", "b.vti"):
        assert main(["info", str(tmp_path / name)]) == 0
        assert "7" in capsys.readouterr().out
    (tmp_path / "bad.vti").write_bytes(b"<VTKFile type='ImageData'>")
    assert main(["info", str(tmp_path / "bad.vti")]) == 2
    assert "bad.vti" in capsys.readouterr().err


@needs_nibabel
def test_nifti_claim_is_checked_before_reading(tmp_path):
    path = save_nifti(tmp_path / "big.nii.gz", np.zeros((64, 64, 64), np.float32))
    with memory_budget_of(1 << 16), pytest.raises(VolumeFormatError, match="memory budget"):
        open_volume(path)


@needs_nibabel
def test_missing_nibabel_says_which_module_and_how(tmp_path, monkeypatch):
    path = save_nifti(tmp_path / "a.nii", RAMP.transpose(2, 1, 0).astype(np.uint8))
    monkeypatch.setitem(sys.modules, "nibabel", None)  # import nibabel now raises ImportError
    with pytest.raises(VolumeFormatError, match=r"'nibabel'.*pip install nibabel") as caught:
        open_volume(path)
    assert "a.nii" in str(caught.value)


def test_any_missing_reader_module_says_which_and_how(tmp_path, monkeypatch):
    import tifffile

    tifffile.imwrite(tmp_path / "a.tif", RAMP.astype(np.uint8))
    monkeypatch.setitem(sys.modules, "tifffile", None)
    with pytest.raises(VolumeFormatError, match=r"a.tif: .*'tifffile', which is missing: pip install tifffile"):
        open_volume(tmp_path / "a.tif")


# -------------------------------------------------------------------------------------- VTK


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize("rectilinear", [False, True])
@pytest.mark.parametrize("dtype", ["uint8", "int16", "float32", "float64"])
def test_legacy_vtk(tmp_path, binary, rectilinear, dtype):
    path = tmp_path / "a.vtk"
    write_legacy(path, {"density": RAMP.astype(dtype)}, spacing=(0.5, 0.75, 2.0), origin=(1, 2, 3),
                 binary=binary, rectilinear=rectilinear)
    volume = open_volume(path)
    assert volume.dims == (7, 6, 5)
    assert volume.spacing == pytest.approx((0.5, 0.75, 2.0))
    assert volume.data.dtype == {"uint8": np.uint8, "int16": np.uint16}.get(dtype, np.float32)
    np.testing.assert_array_equal(as_stored(volume), RAMP.astype(dtype))
    assert volume.metadata["origin"] == pytest.approx([1, 2, 3])
    assert volume.metadata["array"] == "density"
    if binary and dtype in ("uint8", "float32"):
        assert memory_mapped(volume.data)


def test_legacy_vtk_named_array_cells_and_refusals(tmp_path):
    arrays = {"vector": np.zeros(RAMP.shape + (3,), np.float32), "first": RAMP.astype(np.float32),
              "second": (RAMP * 2).astype(np.float32)}
    write_legacy(tmp_path / "a.vtk", arrays, binary=True)
    np.testing.assert_array_equal(open_volume(tmp_path / "a.vtk").data, RAMP)  # the first scalar one
    np.testing.assert_array_equal(open_volume(tmp_path / "a.vtk", array="second").data, RAMP * 2)
    assert open_volume(tmp_path / "a.vtk", array="vector").channel_count == 3  # components are channels
    with pytest.raises(VolumeFormatError, match="no array named 'x'.*'first'"):
        open_volume(tmp_path / "a.vtk", array="x")
    write_legacy(tmp_path / "c.vtk", {"c": RAMP.astype(np.uint8)}, cells=True)
    volume = open_volume(tmp_path / "c.vtk")
    assert volume.dims == (7, 6, 5) and volume.metadata["cell_data"]
    uneven = [np.array([0, 1, 3, 4, 5, 6, 7], np.float32), np.arange(6, dtype=np.float32),
              np.arange(5, dtype=np.float32)]
    write_legacy(tmp_path / "r.vtk", {"r": RAMP}, rectilinear=True, coordinates=uneven)
    with pytest.raises(VolumeFormatError, match="X_COORDINATES are not evenly spaced"):
        open_volume(tmp_path / "r.vtk")
    (tmp_path / "grid.vtk").write_bytes(b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET UNSTRUCTURED_GRID\n")
    with pytest.raises(VolumeFormatError, match="UNSTRUCTURED_GRID is not image data"):
        open_volume(tmp_path / "grid.vtk")


VTI_CASES = [dict(mode="appended"), dict(mode="appended", encode=True), dict(mode="ascii"),
             dict(mode="binary"), dict(mode="appended", compressor="zlib", block_size=100),
             dict(mode="binary", compressor="zlib", block_size=64, header="UInt64"),
             dict(mode="appended", encode=True, compressor="lzma", block_size=128),
             dict(mode="appended", big=True), dict(mode="appended", header="UInt64", big=True),
             dict(mode="appended", compressor="zlib", big=True, block_size=1 << 20)]


@pytest.mark.parametrize("case", VTI_CASES, ids=lambda c: "-".join(str(v) for v in c.values()))
@pytest.mark.parametrize("dtype", ["uint16", "int16", "float32"])
def test_vti(tmp_path, case, dtype):
    path = tmp_path / "a.vti"
    write_vti(path, {"v": np.ones(RAMP.shape + (2,), dtype), "density": RAMP.astype(dtype)},
              spacing=(0.5, 0.75, 2.0), origin=(1, 2, 3), extent_start=(2, 0, -1), **case)
    volume = open_volume(path)
    assert volume.dims == (7, 6, 5) and volume.spacing == (0.5, 0.75, 2.0)
    np.testing.assert_array_equal(as_stored(volume), RAMP.astype(dtype))
    assert volume.metadata["origin"] == [2.0, 2.0, 1.0]  # origin + extent start x spacing
    assert volume.metadata["array"] == "density"
    raw = case["mode"] == "appended" and not case.get("encode") and not case.get("compressor")
    if raw and dtype != "int16" and not case.get("big"):
        assert memory_mapped(volume.data)


def test_vti_cells_names_and_refusals(tmp_path):
    write_vti(tmp_path / "c.vti", {"a": RAMP.astype(np.float32), "b": RAMP.astype(np.float32) + 1}, cells=True)
    volume = open_volume(tmp_path / "c.vti", array="b")
    assert volume.dims == (7, 6, 5) and volume.metadata["cell_data"]
    np.testing.assert_array_equal(volume.data, RAMP + 1)
    text = (tmp_path / "c.vti").read_bytes()
    (tmp_path / "lz4.vti").write_bytes(text.replace(b'header_type="UInt32"',
                                                    b'header_type="UInt32" compressor="vtkLZ4DataCompressor"'))
    with pytest.raises(VolumeFormatError, match="unsupported compressor"):
        open_volume(tmp_path / "lz4.vti")
    (tmp_path / "poly.vti").write_bytes(text.replace(b'type="ImageData"', b'type="PolyData"', 1))
    with pytest.raises(VolumeFormatError, match="not ImageData"):
        open_volume(tmp_path / "poly.vti")
    (tmp_path / "entity.vti").write_bytes(b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "b">]>' + text[21:])
    with pytest.raises(VolumeFormatError, match="entities"):
        open_volume(tmp_path / "entity.vti")


def test_vti_claim_is_checked_before_inflating(tmp_path):
    write_vti(tmp_path / "z.vti", {"z": np.zeros((64, 64, 64), np.float32)}, compressor="zlib")
    with memory_budget_of(1 << 16), pytest.raises(VolumeFormatError, match="memory budget"):
        open_volume(tmp_path / "z.vti")


def test_files_written_by_vtk(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util import numpy_support

    image = vtk.vtkImageData()
    image.SetDimensions(7, 6, 5)
    image.SetSpacing(0.5, 0.75, 2.0)
    image.SetOrigin(1, 2, 3)
    scalars = numpy_support.numpy_to_vtk(RAMP.ravel(), deep=True)
    scalars.SetName("density")
    image.GetPointData().SetScalars(scalars)
    for file_type in (1, 2):  # ASCII, BINARY
        writer = vtk.vtkStructuredPointsWriter()
        writer.SetFileName(str(tmp_path / f"sp{file_type}.vtk"))
        writer.SetInputData(image)
        writer.SetFileType(file_type)
        writer.Write()
    for name, setup in {"raw": lambda w: w.EncodeAppendedDataOff(), "b64": lambda w: None,
                        "ascii": lambda w: w.SetDataModeToAscii(), "inline": lambda w: w.SetDataModeToBinary(),
                        "lzma": lambda w: w.SetCompressorTypeToLZMA(),
                        "none": lambda w: w.SetCompressorTypeToNone()}.items():
        writer = vtk.vtkXMLImageDataWriter()
        writer.SetFileName(str(tmp_path / f"x_{name}.vti"))
        writer.SetInputData(image)
        setup(writer)
        writer.Write()
    for path in sorted(tmp_path.glob("*.vt?")):
        volume = open_volume(path)
        assert volume.spacing == (0.5, 0.75, 2.0), path.name
        np.testing.assert_array_equal(as_stored(volume), RAMP, err_msg=path.name)


# ------------------------------------------------------------------------------------ fuzz


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, tuple[bytes, str]]:
    root = tmp_path_factory.mktemp("seeds")
    small = RAMP[:3, :4, :5]
    storage = small.transpose(2, 1, 0)
    out = {}
    for name in ("n.nii", "n.nii.gz") if nib is not None else ():
        out[name] = (save_nifti(root / name, storage, np.diag([-1.0, 2, 3, 1])).read_bytes(), name[1:])
    for name, kw in {"ascii": {}, "binary": dict(binary=True), "rect": dict(binary=True, rectilinear=True)}.items():
        write_legacy(root / f"{name}.vtk", {"s": small.astype(np.float32)}, **kw)
        out[name] = ((root / f"{name}.vtk").read_bytes(), ".vtk")
    for name, kw in {"raw": {}, "b64": dict(encode=True), "zlib": dict(compressor="zlib", block_size=32),
                     "inline": dict(mode="binary", compressor="zlib", block_size=32)}.items():
        write_vti(root / f"{name}.vti", {"s": small}, **kw)
        out[name] = ((root / f"{name}.vti").read_bytes(), ".vti")
    return out


def _open(tmp_path: Path, blob: bytes, suffix: str) -> None:
    path = tmp_path / f"f{next(_names)}{suffix}"
    path.write_bytes(blob)
    try:
        volume = open_volume(path)
    except VolumeFormatError as exc:
        assert path.name in str(exc)
        # a reader's own message, not open_volume wrapping an exception the reader let escape
        assert exc.__cause__ is None, repr(exc.__cause__)
        return
    assert volume.data.ndim == 3 and np.isfinite(volume.window).all()


@FUZZ
@given(data=st.data())
def test_fuzz_truncated_and_flipped(tmp_path, seeds, data):
    name = data.draw(st.sampled_from(sorted(seeds)))
    blob, suffix = seeds[name]
    cut = data.draw(st.integers(0, len(blob)))
    _open(tmp_path, blob[:cut], suffix)
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(blob) - 1), st.integers(1, 255)), max_size=4))
    mutated = bytearray(blob)
    for at, bits in flips:
        mutated[at] ^= bits
    _open(tmp_path, bytes(mutated), suffix)


def test_vtk_negative_counts_and_zero_block_sizes_are_refused(tmp_path):
    """Found by review: a negative count moved the legacy reader's cursor backwards for ever; a
    compressed .vti block size of 0 made zlib inflate without a limit."""
    legacy = tmp_path / "neg.vtk"
    legacy.write_bytes(b"# vtk DataFile Version 3.0\nx\nBINARY\nDATASET STRUCTURED_POINTS\nDIMENSIONS 2 2 2\n"
                       b"SPACING 1 1 1\nORIGIN 0 0 0\nPOINT_DATA 8\nLOOKUP_TABLE t   -5\n")
    with pytest.raises(VolumeFormatError, match="negative"):
        open_volume(legacy)
    import base64
    import struct
    import zlib

    block = zlib.compress(bytes(1 << 20))  # inflates to 1 MiB, far beyond the 8 bytes claimed
    header = base64.b64encode(struct.pack("<5I", 2, 0, 8, len(block), 0)).decode()
    vti = tmp_path / "bomb.vti"
    vti.write_text(
        '<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt32" compressor="vtkZLibDataCompressor"><ImageData WholeExtent="0 1 0 1 0 1" '
        'Origin="0 0 0" Spacing="1 1 1"><Piece Extent="0 1 0 1 0 1"><PointData Scalars="s">'
        f'<DataArray type="UInt8" Name="s" format="binary">{header}{base64.b64encode(block).decode()}'
        '</DataArray></PointData></Piece></ImageData></VTKFile>\n')
    with pytest.raises(VolumeFormatError, match="block"):
        open_volume(vti)
