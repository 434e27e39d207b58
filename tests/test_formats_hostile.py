"""Hostile and oversized input: budgets before allocation, streamed decompression, data files
beside their header, header-only info, one-line messages (issue 12)."""

from __future__ import annotations

import bz2
import gzip
import json
import os
import subprocess
import sys
import time
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest

from core.errors import VolumeFormatError
from core.io import open_volume, read_header, stack
from core.limits import memory_budget_of
from tests.writers import write_metaimage, write_pvm

ROOT = Path(__file__).resolve().parents[1]
MIB = 1 << 20


def _peak(fn):
    """(result or raised VolumeFormatError, peak bytes traced, seconds)."""
    tracemalloc.start()
    start = time.perf_counter()
    try:
        try:
            result = fn()
        except VolumeFormatError as exc:
            result = exc
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak, time.perf_counter() - start


def _refused(fn, *words):
    result, peak, seconds = _peak(fn)
    assert isinstance(result, VolumeFormatError), f"opened: {result!r}"
    message = str(result)
    assert "\n" not in message, message
    for word in words:
        assert word in message, message
    return message, peak, seconds


def _nrrd(sizes: str, encoding: str, body: bytes, extra: str = "") -> bytes:
    return (f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: {sizes}\nencoding: {encoding}\n"
            f"{extra}\n").encode() + body


# ------------------------------------------------------------------ budgets before allocation

@pytest.mark.parametrize("encoding, pack", [("gzip", gzip.compress), ("bzip2", bz2.compress)])
def test_tiny_compressed_nrrd_claiming_6_gib_is_refused_before_allocating(tmp_path, encoding,
                                                                          pack):
    path = tmp_path / "bomb.nrrd"
    path.write_bytes(_nrrd("2048 2048 1536", encoding, pack(b"\0" * 64)))
    assert path.stat().st_size < 200
    with memory_budget_of(64 * MIB):
        _, peak, seconds = _refused(lambda: open_volume(path), "bomb.nrrd", "6.00 GiB",
                                    "beyond the memory budget")
    assert peak < 2 * MIB and seconds < 2


@pytest.mark.parametrize("encoding, pack", [("gzip", gzip.compress), ("bzip2", bz2.compress)])
def test_short_compressed_stream_fails_early_with_one_array(tmp_path, encoding, pack):
    """Within the budget, a stream that ends short fails as soon as it ends: the one array
    of the claimed size is the only allocation (no zeroed bytearray, no second copy)."""
    path = tmp_path / "short.nrrd"
    path.write_bytes(_nrrd("512 512 128", encoding, pack(b"\1" * 1000)))  # claims 32 MiB
    with memory_budget_of(256 * MIB):
        _, peak, seconds = _refused(lambda: open_volume(path), "truncated",
                                    f"{encoding} data ends after 1000 bytes")
    assert peak < 32 * MIB + 3 * MIB and seconds < 2


def test_gzip_nrrd_inflates_into_one_array(tmp_path):
    data = (np.arange(64 * 128 * 128) % 251).astype(np.uint8).reshape(64, 128, 128)  # 1 MiB
    path = tmp_path / "g.nrrd"
    path.write_bytes(_nrrd("128 128 64", "gzip", gzip.compress(data.tobytes(), 1)))
    vol, peak, _ = _peak(lambda: open_volume(path))
    assert np.array_equal(vol.data, data)
    assert peak < data.nbytes + 2.5 * MIB  # the volume, one decoded chunk, the read buffer


def test_byte_skip_does_not_skip_the_size_check(tmp_path):
    data = np.zeros((4, 4, 4), np.uint8)
    raw = tmp_path / "skip.nrrd"
    raw.write_bytes(_nrrd("4 4 4", "raw", data.tobytes(), "byte skip: 6000000000\n"))
    _refused(lambda: open_volume(raw), "truncated")
    packed = tmp_path / "skipz.nrrd"
    packed.write_bytes(_nrrd("4 4 4", "gzip", gzip.compress(data.tobytes()),
                             "byte skip: 6000000000\n"))
    with memory_budget_of(64 * MIB):
        _, peak, _ = _refused(lambda: open_volume(packed), "beyond the memory budget")
    assert peak < 2 * MIB


def test_compressed_metaimage_claim_is_refused(tmp_path):
    path = tmp_path / "m.mha"
    path.write_bytes(b"ObjectType = Image\nNDims = 3\nDimSize = 4096 4096 1024\n"
                     b"ElementType = MET_USHORT\nCompressedData = True\n"
                     b"ElementDataFile = LOCAL\n" + zlib.compress(b"\0" * 100))
    with memory_budget_of(64 * MIB):
        _, peak, seconds = _refused(lambda: open_volume(path), "m.mha", "32.00 GiB")
    assert peak < 2 * MIB and seconds < 2


def _dds_stream_of_empty_runs(nbytes: int) -> bytes:
    """A DDS v3d stream of nbytes made of width-0 runs of 127: each 10 bits claims 127 bytes."""
    bits = np.concatenate([np.zeros(18, np.uint8),  # skip 1, strip 1
                           np.tile(np.array([1] * 7 + [0] * 3, np.uint8), 8)])
    head = np.packbits(bits[:64]).tobytes()  # bytes 0-7; from byte 3 on the bits repeat every 5
    period = head[3:8]
    body = head[:3] + period * ((nbytes - 3) // 5 + 1)
    return b"DDS v3d\n" + body[:nbytes]


def test_dds_stream_claiming_gigabytes_fails_while_walking(tmp_path):
    path = tmp_path / "runs.pvm"
    path.write_bytes(_dds_stream_of_empty_runs(2 * MIB))  # 1.7 million runs: 200 MiB claimed
    with memory_budget_of(32 * MIB):
        _, peak, seconds = _refused(lambda: open_volume(path), "runs.pvm",
                                    "DDS stream's payload", "beyond the memory budget")
    assert peak < 24 * MIB, f"{peak / MIB:.1f} MiB"  # the stream and its windows, not 200 MiB
    assert seconds < 5


def test_20_mib_dds_stream_is_refused_up_front(tmp_path):
    path = tmp_path / "big.pvm"
    path.write_bytes(_dds_stream_of_empty_runs(20 * MIB))
    with memory_budget_of(64 * MIB):
        _, peak, _ = _refused(lambda: open_volume(path), "decoding the DDS stream")
    assert peak < 2 * MIB


def test_pvm_claim_is_checked(tmp_path):
    path = tmp_path / "p.pvm"
    path.write_bytes(b"PVM2\n60000 60000 60000\n1 1 1\n2\n" + b"\0" * 100)
    with memory_budget_of(64 * MIB):
        _refused(lambda: open_volume(path), "beyond the memory budget")


def _zlib_tiff_claiming(path: Path, width: int, height: int) -> None:
    """A small zlib TIFF whose page headers are then patched to claim width x height."""
    tifffile = pytest.importorskip("tifffile")
    tifffile.imwrite(path, np.zeros((8, 16, 16), np.uint8), compression="zlib",
                     photometric="minisblack")
    with tifffile.TiffFile(path) as tif:
        spots = [(tag.valueoffset, tag.dtype) for page in tif.pages
                 for tag in (page.tags["ImageWidth"], page.tags["ImageLength"])]
    blob = bytearray(path.read_bytes())
    for k, (offset, kind) in enumerate(spots):
        value = width if k % 2 == 0 else height
        size = 2 if int(kind) == 3 else 4
        blob[offset:offset + size] = value.to_bytes(size, "little")
    path.write_bytes(bytes(blob))


def test_zlib_tiff_claiming_gigabytes_is_refused_before_decoding(tmp_path):
    path = tmp_path / "z.tif"
    _zlib_tiff_claiming(path, 60000, 60000)
    assert read_header(path).claimed_bytes == 8 * 60000 * 60000
    with memory_budget_of(64 * MIB):
        _, peak, seconds = _refused(lambda: open_volume(path), "z.tif", "26.82 GiB",
                                    "beyond the memory budget")
    assert peak < 4 * MIB and seconds < 2


def test_tiff_strip_claiming_more_than_the_file_is_refused_before_decoding(tmp_path):
    """A damaged StripByteCounts (here: 48 MiB in a file of a few hundred bytes) is refused
    before the decoder allocates what it claims."""
    import tifffile

    path = tmp_path / "strip.tif"
    tifffile.imwrite(path, np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7), photometric="minisblack",
                     compression="zlib")
    with tifffile.TiffFile(path) as tif:
        counts = tif.pages[0].tags["StripByteCounts"]
        assert counts.count == 1  # the value sits in the tag itself
        spot = counts.valueoffset
    blob = bytearray(path.read_bytes())
    blob[spot:spot + 4] = (48 * MIB).to_bytes(4, "little")
    path.write_bytes(bytes(blob))
    with memory_budget_of(16 * MIB):
        _, peak, _ = _refused(lambda: open_volume(path), "strip.tif", "claims bytes", "damaged or truncated")
    assert peak < 4 * MIB


def _write_png(path: Path, img: np.ndarray) -> None:
    import OpenImageIO as oiio  # noqa: N813 (its documented name)

    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 1, str(img.dtype))
    assert out.open(str(path), spec)
    assert out.write_image(img[..., None])
    out.close()


def test_links_to_one_png_are_budgeted_before_any_slice_is_read(tmp_path, monkeypatch):
    pytest.importorskip("OpenImageIO")
    _write_png(tmp_path / "one.png", np.zeros((256, 256), np.uint16))
    folder = tmp_path / "stack"
    folder.mkdir()
    for k in range(20):
        (folder / f"s{k:02d}.png").symlink_to(tmp_path / "one.png")

    def no_pixels(path):
        raise AssertionError(f"{path} was decoded before the budget was checked")

    monkeypatch.setattr(stack, "_read_slice", no_pixels)
    with memory_budget_of(2 * MIB):  # 20 x 128 KiB = 2.5 MiB
        _refused(lambda: open_volume(folder), "20 slices", "2.50 MiB")
    assert read_header(folder).dims == (256, 256, 20)


def test_openvdb_grid_is_budgeted_from_its_metadata(tmp_path, monkeypatch):
    from core.io.vdb import find_openvdb

    vdb = find_openvdb()
    if vdb is None:
        pytest.skip("the openvdb module is not importable (comes with Blender/bpy)")
    grid = vdb.FloatGrid()
    grid.fill((0, 0, 0), (199, 199, 199), 1.0)  # a 200^3 box: 30.5 MiB densified
    grid.name = "density"
    vdb.write(str(tmp_path / "box.vdb"), grids=[grid])
    assert read_header(tmp_path / "box.vdb").dims == (200, 200, 200)

    def no_tree(*args):
        raise AssertionError("openvdb read the tree before the budget was checked")

    monkeypatch.setattr(vdb, "read", no_tree)
    with memory_budget_of(16 * MIB):
        _refused(lambda: open_volume(tmp_path / "box.vdb"), "box.vdb", "beyond the memory budget")


# ----------------------------------------------------------- data files beside their header

def _nhdr(folder: Path, name: str, target: str, extra: str = "") -> Path:
    path = folder / name
    path.write_text("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n"
                    f"{extra}data file: {target}\n")
    return path


@pytest.fixture
def outside(tmp_path) -> Path:
    """A folder with a header, and the data file one folder up."""
    folder = tmp_path / "inner"
    folder.mkdir()
    (tmp_path / "secret.raw").write_bytes(bytes(range(8)))
    (folder / "sub").mkdir()
    (folder / "sub" / "ok.raw").write_bytes(bytes(range(8)))
    return folder


@pytest.mark.parametrize("target", ["../secret.raw", "{abs}", "~/secret.raw", "link.raw"])
def test_nrrd_data_file_outside_the_folder_is_refused(outside, target):
    (outside / "link.raw").symlink_to(outside.parent / "secret.raw")
    target = target.format(abs=outside.parent / "secret.raw")
    header = _nhdr(outside, "h.nhdr", target)
    _refused(lambda: open_volume(header), "h.nhdr", "outside the header's folder"
             if target != "link.raw" else "links outside")
    if not target.startswith("~"):
        vol = open_volume(header, allow_external_data=True)
        assert vol.data.ravel().tolist() == list(range(8))


def test_data_file_below_the_folder_is_fine(outside):
    vol = open_volume(_nhdr(outside, "h.nhdr", "sub/ok.raw"))
    assert vol.data.ravel().tolist() == list(range(8))


def test_metaimage_and_dat_data_files_follow_the_rule(outside):
    mhd = outside / "m.mhd"
    mhd.write_text("ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\n"
                   "ElementDataFile = ../secret.raw\n")
    _refused(lambda: open_volume(mhd), "m.mhd", "outside the header's folder")
    assert open_volume(mhd, allow_external_data=True).dims == (2, 2, 2)
    dat = outside / "d.dat"
    dat.write_text("ObjectFileName: ../secret.raw\nResolution: 2 2 2\nFormat: UCHAR\n")
    _refused(lambda: open_volume(dat), "d.dat", "outside the header's folder")
    mhd.write_text(mhd.read_text().replace("../secret.raw", "sub/ok.raw")
                   .replace("ElementType", "HeaderSize = -2\nElementType"))
    _refused(lambda: open_volume(mhd, allow_external_data=True), "a negative offset")


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.pvm"
    os.mkfifo(fifo)
    _refused(lambda: open_volume(fifo), "pipe.pvm", "not a regular file (a FIFO)")
    header = _nhdr(tmp_path, "f.nhdr", "pipe.pvm")
    _refused(lambda: open_volume(header), "pipe.pvm", "a FIFO")
    result = subprocess.run([sys.executable, "-m", "core", "info", str(fifo)], cwd=ROOT,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "a FIFO" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------ header-only info

def test_info_reads_headers_only(tmp_path):
    path = tmp_path / "huge.nrrd"
    path.write_bytes(_nrrd("2048 2048 1536", "gzip", gzip.compress(b"\0" * 10)))
    with memory_budget_of(64 * MIB):  # the claim is beyond the budget: info still answers
        header, peak, seconds = _peak(lambda: read_header(path))
    assert header.dims == (2048, 2048, 1536) and header.claimed_bytes == 2048 * 2048 * 1536
    assert peak < MIB and seconds < 1
    result = subprocess.run([sys.executable, "-m", "core", "info", str(path), "--json"],
                            cwd=ROOT, capture_output=True, text=True, timeout=60,
                            env={**os.environ, "VOLRAY_MEMORY_BUDGET": "64M"})
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["dims"] == [2048, 2048, 1536] and info["format"] == "nrrd"
    assert info["claimed_bytes"] == 2048 * 2048 * 1536 and "range" not in info
    assert set(info) >= {"dims", "dtype", "spacing", "window", "extent", "metadata"}
    ranged = subprocess.run([sys.executable, "-m", "core", "info", str(path), "--range"],
                            cwd=ROOT, capture_output=True, text=True, timeout=60,
                            env={**os.environ, "VOLRAY_MEMORY_BUDGET": "64M"})
    assert ranged.returncode == 2 and "beyond the memory budget" in ranged.stderr


@pytest.mark.parametrize("compress", [False, "v3d"])
def test_info_matches_the_volume(tmp_path, compress):
    data = np.arange(5 * 6 * 7, dtype=np.uint8).reshape(5, 6, 7)
    write_pvm(tmp_path / "v.pvm", data, spacing=(1, 2, 3), compress=compress,
              description="d")
    header, vol = read_header(tmp_path / "v.pvm"), open_volume(tmp_path / "v.pvm")
    assert (header.dims, header.spacing, header.volume_dtype) == \
        (vol.dims, vol.spacing, vol.data.dtype)
    assert header.claimed_bytes == vol.data.nbytes
    if not compress:
        assert header.metadata["description"] == "d"


def test_info_escapes_control_characters(tmp_path):
    path = tmp_path / "evil.pvm"
    path.write_bytes(b"PVM3\n2 2 2\n1 1 1\n1\n" + bytes(range(8)) +
                     b"\x1b]0;owned\x07\0\x1b[2J\0\0\0")
    nrrd = tmp_path / "evil.nrrd"
    nrrd.write_bytes(_nrrd("2 2 2", "raw", bytes(8), "content: \x1b[2Jgone\n"))
    for target in (path, nrrd):
        result = subprocess.run([sys.executable, "-m", "core", "info", str(target)], cwd=ROOT,
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        assert "\x1b" not in result.stdout and "\x07" not in result.stdout
        assert "\\x1b" in result.stdout


# ------------------------------------------------------------------------ one-line messages

@pytest.mark.parametrize("compression", [None, "zlib"])
def test_truncated_tiff_is_refused_in_one_line(tmp_path, compression, capfd):
    """Not mmap's message, not tifffile's log lines, and not the pages that survived."""
    tifffile = pytest.importorskip("tifffile")
    tifffile.imwrite(tmp_path / "t.tif", np.ones((6, 32, 32), np.uint8), compression=compression)
    blob = (tmp_path / "t.tif").read_bytes()
    (tmp_path / "t.tif").write_bytes(blob[:len(blob) // 2])
    message = _refused(lambda: open_volume(tmp_path / "t.tif"), "t.tif")[0]
    assert "mmap length" not in message
    assert "truncated" in message or "damaged TIFF" in message
    assert capfd.readouterr().err == ""


def test_damaged_png_gives_one_line(tmp_path):
    pytest.importorskip("OpenImageIO")
    _write_png(tmp_path / "a.png", np.zeros((16, 16), np.uint8))
    blob = (tmp_path / "a.png").read_bytes()
    (tmp_path / "b.png").write_bytes(blob[:40])
    folder = tmp_path
    _refused(lambda: open_volume(folder / "b.png"), "b.png")


def test_dat_with_zero_slice_thickness_names_the_dat(tmp_path):
    (tmp_path / "v.raw").write_bytes(bytes(8))
    (tmp_path / "v.dat").write_text("ObjectFileName: v.raw\nResolution: 2 2 2\n"
                                    "SliceThickness: 0 0 0\nFormat: UCHAR\n")
    message = _refused(lambda: open_volume(tmp_path / "v.dat"), "spacing")[0]
    assert message.startswith(str(tmp_path / "v.dat"))


@pytest.mark.parametrize("spacings", ["0 1 1", "inf 1 1", "1 -inf 1"])
def test_nrrd_bad_spacings_are_refused(tmp_path, spacings):
    path = tmp_path / "s.nrrd"
    path.write_bytes(_nrrd("2 2 2", "raw", bytes(8), f"spacings: {spacings}\n"))
    _refused(lambda: open_volume(path), "s.nrrd", "spacing")
    assert open_volume(path, spacing=(1, 1, 1)).spacing == (1, 1, 1)  # a hint overrides


def test_nrrd_nan_spacing_is_said(tmp_path):
    path = tmp_path / "n.nrrd"
    path.write_bytes(_nrrd("2 2 2", "raw", bytes(8), "spacings: 2 nan 3\n"))
    vol = open_volume(path)
    assert vol.spacing == (2, 1, 3) and vol.metadata["spacing_unknown"] == [1]


@pytest.mark.parametrize("value, word", [("nan", "nan"), ("300", "300"), ("1.5", "1.5"),
                                         ("-1", "-1"), ("x7", "x7")])
def test_ascii_values_that_do_not_fit_are_refused(tmp_path, value, word):
    path = tmp_path / "a.nrrd"
    path.write_bytes(_nrrd("2 2 2", "ascii", f"1 2 3 {value} 5 6 7 8".encode()))
    _refused(lambda: open_volume(path), "a.nrrd", word)


def test_ascii_numbers_split_across_chunks(tmp_path, monkeypatch):
    from core.io import voxels

    monkeypatch.setattr(voxels, "_CHUNK", 7)
    data = np.arange(27, dtype=np.uint16).reshape(3, 3, 3) * 1000
    path = tmp_path / "a.nrrd"
    path.write_bytes(_nrrd("3 3 3", "ascii", " ".join(map(str, data.ravel())).encode())
                     .replace(b"uint8", b"uint16"))
    assert np.array_equal(open_volume(path).data, data)


def test_metaimage_from_the_end_needs_opt_in(tmp_path):
    data = np.arange(8, dtype=np.uint8).reshape(2, 2, 2)
    write_metaimage(tmp_path / "e.mhd", data, header_size=10)
    text = (tmp_path / "e.mhd").read_text().replace("HeaderSize = 10", "HeaderSize = -1")
    (tmp_path / "e.mhd").write_text(text)
    _refused(lambda: open_volume(tmp_path / "e.mhd"), "e.mhd", "allow external data")
    assert np.array_equal(open_volume(tmp_path / "e.mhd", allow_external_data=True).data, data)


def test_dicom_length_fields_cannot_allocate_beyond_the_file(tmp_path):
    """pydicom reads a value's stated length at once: a 400-byte file used to take 700 MiB."""
    pytest.importorskip("pydicom")
    from tests.writers import write_dicom_frames

    blob = bytearray(write_dicom_frames(tmp_path / "f.dcm", np.zeros((2, 3, 4), np.uint16)))
    (tmp_path / "f.dcm").unlink()
    where = blob.index(b"\x28\x00\x10\x00")  # (0028,0010) Rows: explicit VR "US", length 2
    for k, spot in enumerate((where + 6, 132 + 8)):  # a huge element length, in two places
        folder = tmp_path / f"c{k}"
        folder.mkdir()
        bad = bytearray(blob)
        bad[spot:spot + 4] = (0x7FFFFFF0).to_bytes(4, "little")
        (folder / "f.dcm").write_bytes(bytes(bad[:400]))
        result, peak, _ = _peak(lambda folder=folder: open_volume(folder / "f.dcm"))
        assert isinstance(result, VolumeFormatError)
        assert peak < 8 * MIB, f"{peak >> 20} MiB"


def test_openvdb_size_fields_cannot_make_openvdb_allocate(tmp_path):
    """Every 4-byte field of a small VDB's headers set to 2^31 - 1, in turn: openvdb must
    fail at once (its allocations are capped while it reads), never take gigabytes."""
    from core.io.vdb import find_openvdb

    vdb = find_openvdb()
    if vdb is None:
        pytest.skip("the openvdb module is not importable (comes with Blender/bpy)")
    grid = vdb.FloatGrid()
    grid.fill((0, 0, 0), (3, 3, 3), 1.0)
    grid.name = "density"
    vdb.write(str(tmp_path / "seed.vdb"), grids=[grid])
    blob = (tmp_path / "seed.vdb").read_bytes()
    start = time.perf_counter()
    for spot in range(8, min(len(blob), 400) - 4, 4):
        bad = bytearray(blob)
        bad[spot:spot + 4] = (0x7FFFFFFF).to_bytes(4, "little")
        (tmp_path / "f.vdb").write_bytes(bytes(bad))
        try:
            open_volume(tmp_path / "f.vdb")
        except VolumeFormatError as exc:
            assert exc.__cause__ is None, exc
    assert time.perf_counter() - start < 30


def test_a_data_file_name_with_a_nul_is_the_readers_own_error(tmp_path):
    """Found by the MetaImage fuzzer: a NUL in ElementDataFile reached os.lstat (ValueError)."""
    header = tmp_path / "nul.mhd"
    header.write_bytes(b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = a\x00b.raw\n")
    with pytest.raises(VolumeFormatError, match="NUL") as info:
        open_volume(header)
    assert info.value.__cause__ is None
