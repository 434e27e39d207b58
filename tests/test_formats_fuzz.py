"""Fuzzing: truncated and bit-flipped files of every format raise nothing but
VolumeFormatError (or open as some volume), from the readers and from open_volume, under a
small memory budget and with a small peak of memory; header reads likewise."""

from __future__ import annotations

import bz2
import gzip
import itertools
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import VolumeFormatError
from core.io import open_volume, read_header
from core.io.dicom import read_dicom
from core.io.metaimage import read_metaimage
from core.io.nrrd import read_nrrd
from core.io.pvm import read_pvm
from core.io.sidecar import read_raw_auto
from core.io.stack import read_stack, read_tiff
from core.io.vdb import find_openvdb, read_vdb
from core.limits import memory_budget_of
from core.volume import Volume
from tests.writers import write_dicom_frames, write_metaimage, write_pvm

FUZZ = settings(max_examples=150, deadline=None, database=None,  # no .hypothesis/ in the repo
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
SHORT = settings(FUZZ, max_examples=40)  # formats whose libraries parse slowly
BUDGET = 16 << 20  # the memory budget while fuzzing: far beyond any seed, far below a bomb
PEAK = 40 << 20  # the most memory one fuzzed read may take
_names = itertools.count()


def _seed_volume(dtype: str) -> np.ndarray:
    rng = np.random.default_rng(7)
    base = np.linspace(0, 200, 5 * 6 * 7).reshape(5, 6, 7) + rng.normal(0, 4, (5, 6, 7))
    return (base * (200 if dtype == "uint16" else 1)).clip(0, None).astype(dtype)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, tuple[bytes, str]]:
    """Small valid files of every kind the fuzzers mutate, and their suffix."""
    root = tmp_path_factory.mktemp("seeds")
    out = {}
    cases = {"pvm3": dict(version=3), "pvm1": dict(version=1),
             "pvm2_16": dict(version=2, dtype="uint16"), "dds": dict(compress="v3d"),
             "dds_16": dict(compress="v3e", dtype="uint16")}
    for name, kw in cases.items():
        dtype = kw.pop("dtype", "uint8")
        write_pvm(root / f"{name}.pvm", _seed_volume(dtype), spacing=(1, 2, 3),
                  description="fuzz", **kw)
        out[name] = ((root / f"{name}.pvm").read_bytes(), ".pvm")
    data = _seed_volume("uint16")
    head = ("NRRD0004\ntype: uint16\ndimension: 3\nsizes: 7 6 5\nendian: big\n"
            "spacings: 1 1 2\nencoding: {}\n\n")
    out["nrrd_raw"] = (head.format("raw").encode() + data.astype(">u2").tobytes(), ".nrrd")
    out["nrrd_gz"] = (head.format("gzip").encode() + gzip.compress(data.tobytes()), ".nrrd")
    out["nrrd_bz2"] = (head.format("bzip2").encode() + bz2.compress(data.tobytes()), ".nrrd")
    out["nrrd_txt"] = (head.format("ascii").encode() +
                       " ".join(map(str, data.ravel()[:60])).encode(), ".nrrd")
    write_metaimage(root / "m.mha", data, spacing=(1, 1, 2), compressed=True)
    out["mha_z"] = ((root / "m.mha").read_bytes(), ".mha")
    write_metaimage(root / "r.mha", data, spacing=(1, 1, 2))
    out["mha"] = ((root / "r.mha").read_bytes(), ".mha")
    # detached headers: the data file d.raw lies beside the fuzzed header
    out["nhdr"] = (b"NRRD0004\ntype: uint16\ndimension: 3\nsizes: 7 6 5\nendian: little\n"
                   b"encoding: raw\nspacings: 1 1 2\ndata file: d.raw\n", ".nhdr")
    out["mhd"] = (b"ObjectType = Image\nNDims = 3\nDimSize = 7 6 5\n"
                  b"ElementType = MET_USHORT\nElementSpacing = 1 1 2\nHeaderSize = 0\n"
                  b"ElementDataFile = d.raw\n", ".mhd")
    out["dat"] = (b"ObjectFileName: d.raw\nResolution: 7 6 5\nSliceThickness: 1 1 2\n"
                  b"Format: USHORT\nByteOrder: LittleEndian\nObjectModel: I\n", ".dat")
    import tifffile

    for name, kw in (("tiff", {}), ("tiff_z", {"compression": "zlib"})):
        tifffile.imwrite(root / f"{name}.tif", data, photometric="minisblack", **kw)
        out[name] = ((root / f"{name}.tif").read_bytes(), ".tif")
    import OpenImageIO as oiio  # noqa: N813 (its documented name)

    png = oiio.ImageOutput.create(str(root / "s.png"))
    assert png.open(str(root / "s.png"), oiio.ImageSpec(7, 6, 1, "uint16"))
    assert png.write_image(data[0][..., None])
    png.close()
    out["png"] = ((root / "s.png").read_bytes(), ".png")
    out["dicom"] = (write_dicom_frames(root / "f.dcm", data), ".dcm")
    vdb = find_openvdb()
    if vdb is not None:
        grid = vdb.FloatGrid()
        grid.copyFromArray(data.astype(np.float32) + 1)
        grid.name = "density"
        vdb.write(str(root / "v.vdb"), grids=[grid])
        out["vdb"] = ((root / "v.vdb").read_bytes(), ".vdb")
    return out


def _mutate(blob: bytes, cut: float, flips: list[int]) -> bytes:
    data = bytearray(blob[: max(0, int(len(blob) * cut))])
    for f in flips:
        if data:
            data[f % len(data)] ^= 1 << (f // len(data) % 8) if len(data) else 0
    return bytes(data)


def _check(reader, path: Path) -> None:
    """Only VolumeFormatError, raised by the reader itself: open_volume's safety net (which
    wraps anything else and chains it as __cause__) must not have been needed. Under a small
    budget, the peak of memory stays small."""
    tracemalloc.start()
    try:
        with memory_budget_of(BUDGET):
            for fn in (reader, open_volume, read_header):
                try:
                    result = fn(path)
                except VolumeFormatError as exc:
                    assert path.name in str(exc) or "d.raw" in str(exc)
                    assert "\n" not in str(exc)
                    assert exc.__cause__ is None, f"a reader let {exc.__cause__!r} escape"
                    continue
                if fn is not read_header:  # some volume: acceptable
                    assert isinstance(result, Volume) and result.data.ndim == 3
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < PEAK, f"peak {peak >> 20} MiB"


def _place(tmp_path: Path, blob: bytes, suffix: str) -> Path:
    """The fuzzed file in a folder of its own (a DICOM read takes in its folder), beside
    the data file that detached headers name."""
    folder = tmp_path / f"case{next(_names)}"
    folder.mkdir()
    (folder / "d.raw").write_bytes(_seed_volume("uint16").astype("<u2").tobytes())
    path = folder / f"f{suffix}"
    path.write_bytes(blob)
    return path


mutations = dict(cut=st.one_of(st.just(1.0), st.floats(0.0, 1.0)),
                 flips=st.lists(st.integers(0, 1 << 20), max_size=6))


@FUZZ
@given(kind=st.sampled_from(["pvm3", "pvm1", "pvm2_16", "dds", "dds_16"]), **mutations)
def test_fuzz_pvm(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    _check(read_pvm, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@FUZZ
@given(kind=st.sampled_from(["nrrd_raw", "nrrd_gz", "nrrd_bz2", "nrrd_txt"]), **mutations)
def test_fuzz_nrrd(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    _check(read_nrrd, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@FUZZ
@given(kind=st.sampled_from(["mha", "mha_z"]), **mutations)
def test_fuzz_metaimage(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    _check(read_metaimage, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@FUZZ
@given(header=st.binary(max_size=200), body=st.binary(max_size=300))
def test_fuzz_random_bytes_behind_each_magic(tmp_path, header, body):
    for magic, reader in ((b"DDS v3d\n", read_pvm), (b"PVM3\n", read_pvm),
                          (b"NRRD0004\n", read_nrrd), (b"NDims = 3\n", read_metaimage)):
        path = tmp_path / f"r{next(_names)}.bin"
        path.write_bytes(magic + header + b"\n\n" + body)
        _check(reader, path)


@FUZZ
@given(kind=st.sampled_from(["nhdr", "mhd", "dat"]), **mutations)
def test_fuzz_detached_headers(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    path = _place(tmp_path, _mutate(blob, cut, flips), suffix)
    _check({"nhdr": read_nrrd, "mhd": read_metaimage, "dat": read_raw_auto}[kind], path)


@SHORT
@given(kind=st.sampled_from(["tiff", "tiff_z"]), **mutations)
def test_fuzz_tiff(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    _check(read_tiff, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@SHORT
@given(**mutations)
def test_fuzz_png(tmp_path, seeds, cut, flips):
    blob, suffix = seeds["png"]
    _check(read_stack, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@SHORT
@given(**mutations)
def test_fuzz_dicom(tmp_path, seeds, cut, flips):
    blob, suffix = seeds["dicom"]
    _check(read_dicom, _place(tmp_path, _mutate(blob, cut, flips), suffix))


@SHORT
@given(**mutations)
def test_fuzz_vdb(tmp_path, seeds, cut, flips):
    if "vdb" not in seeds:
        pytest.skip("the openvdb module is not importable (comes with Blender/bpy)")
    blob, suffix = seeds["vdb"]
    _check(read_vdb, _place(tmp_path, _mutate(blob, cut, flips), suffix))
