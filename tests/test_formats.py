"""Volume file formats: the shared real data, round trips of every format, bad input, memory."""

from __future__ import annotations

import gzip
import os
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from core.errors import VolumeFormatError
from core.io import dds, open_volume, read_header, volume_sources
from core.io.pvm import read_pvm
from core.io.vdb import find_openvdb
from tests.writers import dds_encode, decode_speedup, interleave, write_metaimage, write_pvm

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "volumes"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(),
                                  reason=f"shared test volumes not found at {SHARED}")
RNG = np.random.default_rng(20240612)
pytestmark = pytest.mark.filterwarnings("ignore:datetime.datetime.utcnow:DeprecationWarning")


def reference_dds(stream: bytes) -> tuple[int, int, bytes]:
    """A literal transcription of PVM.md section 2: slow, obviously right, for small inputs."""
    nbits = len(stream) * 8
    pos = 0

    def bits(n: int) -> int:
        nonlocal pos
        v = 0
        for _ in range(n):
            bit = (stream[pos >> 3] >> (7 - (pos & 7))) & 1 if pos < nbits else 0
            v = (v << 1) | bit
            pos += 1
        return v

    skip, strip = bits(2) + 1, bits(16) + 1
    out = bytearray()
    while n := bits(7):
        c = bits(3)
        b = c + 1 if c else 0
        for _ in range(n):
            d = bits(b) - (1 << b) // 2
            i = len(out)
            if strip == 1 or i <= strip:
                act = (out[i - 1] if i else 0) + d
            else:
                act = out[i - 1] + out[i - strip] - out[i - strip - 1] + d
            out.append(act % 256)
    return skip, strip, bytes(out)


def reference_deinterleave(data: bytes, skip: int) -> bytes:
    out = bytearray(len(data))
    o = 0
    for k in range(skip):
        cnt = len(range(k, len(data), skip))
        out[k::skip] = data[o:o + cnt]
        o += cnt
    return bytes(out)


def volume(shape: tuple[int, int, int], dtype: str = "uint8") -> np.ndarray:
    """A smooth field with noise: compresses like real data, not trivially."""
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    field = np.exp(-3 * (x * x + y * y + z * z))
    top = {"uint8": 255, "uint16": 65535, "int16": 30000, "float32": 1.0}[dtype]
    noisy = field * top * 0.9 + RNG.normal(0, top * 0.02, shape)
    if dtype == "float32":
        return noisy.astype(np.float32)
    lo = -top if dtype == "int16" else 0
    return noisy.clip(lo, top).astype(dtype)


# --------------------------------------------------------------------- the shared real data

SHARED_CASES = [  # file, hints, dims (W H D), dtype, spacing -- as the README states
    ("Bucky.pvm", {}, (32, 32, 32), np.uint8, (1, 1, 1)),
    ("Daisy.pvm", {}, (192, 180, 168), np.uint8, (1, 1, 1)),
    ("Drop.pvm", {}, (256, 256, 8), np.uint8, (1, 1, 1)),
    ("hydrogenatom.raw", {"dims": (128, 128, 128), "dtype": "uint8"}, (128, 128, 128),
     np.uint8, (1, 1, 1)),
    ("HeadMRVolume.mhd", {}, (48, 62, 42), np.uint8, (4, 4, 4)),
    ("HeadMRVolume.raw", {}, (48, 62, 42), np.uint8, (4, 4, 4)),  # found via its .mhd
]


@needs_shared
@pytest.mark.parametrize("name, hints, dims, dtype, spacing", SHARED_CASES)
def test_shared_volumes_open_as_the_readme_says(name, hints, dims, dtype, spacing):
    vol = open_volume(SHARED / name, **hints)
    assert vol.dims == dims
    assert vol.data.dtype == dtype
    assert vol.spacing == spacing
    assert vol.metadata["path"].endswith((name, "HeadMRVolume.mhd"))
    assert np.ptp(vol.data) > 0


@needs_shared
def test_shared_pvm_metadata_and_reference_bytes():
    bucky = open_volume(SHARED / "Bucky.pvm")
    assert bucky.metadata["format"] == "pvm"
    assert bucky.metadata["pvm_version"] == 3
    assert bucky.metadata["compression"] == "dds v3d"
    assert bucky.metadata["description"] == "Bucky Ball"
    assert "AVS" in bucky.metadata["courtesy"]
    blob = (SHARED / "Bucky.pvm").read_bytes()
    skip, strip, ref = reference_dds(blob[8:])
    payload = reference_deinterleave(ref, skip)
    header = b"PVM3\n32 32 32\n1 1 1\n1\n"
    assert payload.startswith(header)
    assert bucky.data.tobytes() == payload[len(header):len(header) + 32 ** 3]
    assert open_volume(SHARED / "Drop.pvm").metadata["pvm_version"] == 1


@needs_shared
def test_shared_dds_streams_match_the_reference_decoder():
    for name in ("Bucky.pvm", "Drop.pvm"):
        blob = (SHARED / name).read_bytes()
        skip, strip, ref = reference_dds(blob[8:])
        for scatter in (False, True):
            ours, s1, s2 = dds.decode_stream(blob[8:], scatter=scatter)
            assert (s1, s2) == (skip, strip)
            assert ours.tobytes() == ref


@needs_shared
def test_shared_headmr_is_memory_mapped():
    vol = open_volume(SHARED / "HeadMRVolume.mhd")
    assert isinstance(vol.data, np.memmap)
    raw = np.fromfile(SHARED / "HeadMRVolume.raw", dtype=np.uint8).reshape(42, 62, 48)
    assert np.array_equal(vol.data, raw)


# ------------------------------------------------------------------------------ DDS codec

@pytest.mark.parametrize("seed", range(40))
def test_dds_decoder_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 2500))
    kind = seed % 4
    if kind == 0:
        payload = rng.integers(0, 256, n, dtype=np.uint8)
    elif kind == 1:
        payload = (np.cumsum(rng.integers(-3, 4, n)) % 256).astype(np.uint8)
    elif kind == 2:
        payload = np.zeros(n, np.uint8)
        payload[rng.integers(0, n, 4)] = rng.integers(1, 256, 4)
    else:
        payload = np.tile(rng.integers(0, 256, 7, dtype=np.uint8), n // 7 + 1)[:n]
    skip, strip = int(rng.integers(1, 5)), int(rng.integers(1, 80))
    run_length = [None, 1, 7, 127][seed % 4]
    blob = dds_encode(payload, skip=skip, strip=strip, run_length=run_length,
                      v3e=bool(seed % 3 == 0))
    ref_skip, ref_strip, ref = reference_dds(blob[8:])
    assert (ref_skip, ref_strip) == (skip, strip)
    for scatter in (False, True):
        ours, s1, s2 = dds.decode_stream(blob[8:], scatter=scatter)
        assert ours.tobytes() == ref
    assert reference_deinterleave(ref, skip) == payload.tobytes()
    assert np.array_equal(dds.decode(blob), payload)


def test_dds_chunk_and_batch_boundaries(monkeypatch):
    """The walk hands positions over in chunks and deltas are decoded in batches: make both
    tiny so every boundary case is crossed, and compare with the reference."""
    payload = (np.cumsum(RNG.integers(-9, 10, 3000)) % 256).astype(np.uint8)
    payload[1000:1800] = 0  # width-0 runs, for the scattering path
    blob = dds_encode(payload, skip=2, strip=37, run_length=None)
    ref = reference_dds(blob[8:])[2]
    for chunk, batch in ((1, 1), (2, 3), (3, 50), (1000, 7)):
        monkeypatch.setattr(dds, "_WALK_CHUNK", chunk)
        monkeypatch.setattr(dds, "_BATCH", batch)
        for scatter in (False, True):
            assert dds.decode_stream(blob[8:], scatter=scatter)[0].tobytes() == ref


def test_dds_prediction_is_not_a_2d_prefix_sum():
    """The predictor's out[i-1] runs on across row ends, so it is a column cumulative sum
    followed by a *flat* one; a 2D prefix sum over rows of ``strip`` differs in column 0."""
    strip, rows = 5, 4
    d = RNG.integers(0, 256, strip * rows).astype(np.uint8)
    out = bytearray()
    for i, di in enumerate(d.tolist()):
        if i <= strip:
            out.append(((out[i - 1] if i else 0) + di) % 256)
        else:
            out.append((out[i - 1] + out[i - strip] - out[i - strip - 1] + di) % 256)
    grid = np.zeros(strip * rows * dds._COL_BLOCK, np.uint8)
    grid[: d.size] = d
    ours = dds._unpredict(grid, d.size, strip)
    assert ours.tobytes() == bytes(out)
    prefix2d = np.cumsum(np.cumsum(d.reshape(rows, strip), 0, dtype=np.uint8), 1,
                         dtype=np.uint8).reshape(-1)
    assert prefix2d.tobytes() != bytes(out)


def test_dds_v3e_deinterleaves_in_chunks():
    data = np.arange(3 * 10, dtype=np.uint8)
    chunked = interleave(data, 3, block=4)  # chunks of 12 bytes
    assert np.array_equal(dds.deinterleave(chunked, 3, block=4), data)
    assert not np.array_equal(dds.deinterleave(chunked, 3), data)


@pytest.mark.skipif(os.environ.get("VOLRAY_SKIP_TIMING") == "1", reason="VOLRAY_SKIP_TIMING=1")
def test_dds_decodes_16_mib_at_least_20_times_faster_than_bit_by_bit():
    """The decoder walks runs, not bits: per byte it is measured against the bit-by-bit reader
    in the same process, in turn, so the bound holds on a loaded machine (an absolute second
    did not: CI's shared cores took 1.39 s). About 50x on an idle machine; a per-byte Python
    loop would be a few times at most."""
    seconds, speedup = decode_speedup(1 << 24)
    assert speedup > 20, f"decoding a 2^24-byte payload took {seconds:.2f} s, {speedup:.0f}x"


# ------------------------------------------------------------------------------------ PVM

@pytest.mark.parametrize("version", [1, 2, 3])
@pytest.mark.parametrize("compress", [False, "v3d", "v3e"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
def test_pvm_round_trip(tmp_path, version, compress, dtype):
    data = volume((7, 13, 21), dtype)
    spacing = (0.5, 0.75, 2.5) if version > 1 else (1.0, 1.0, 1.0)
    path = tmp_path / "v.pvm"
    write_pvm(path, data, spacing=spacing, version=version, compress=compress,
              description="synthetic", courtesy="VolRay tests", parameter="p=1",
              comment="16-bit" if dtype == "uint16" else "")
    vol = open_volume(path)
    assert vol.data.dtype == dtype and vol.data.dtype.isnative
    assert np.array_equal(vol.data, data)
    assert vol.spacing == spacing
    assert vol.metadata["format"] == "pvm"
    assert vol.metadata["compression"] == (f"dds {compress}" if compress else None)
    if version == 3:
        assert vol.metadata["description"] == "synthetic"
        assert vol.metadata["courtesy"] == "VolRay tests"
        assert vol.metadata["parameter"] == "p=1"
    if not compress and dtype == "uint8":
        assert isinstance(vol.data, np.memmap)


def test_pvm_16bit_is_stored_big_endian(tmp_path):
    data = np.array([[[0x0102, 0xA0B0]]], dtype=np.uint16)
    write_pvm(tmp_path / "be.pvm", data, version=2)
    blob = (tmp_path / "be.pvm").read_bytes()
    assert blob.endswith(b"\x01\x02\xa0\xb0")
    assert open_volume(tmp_path / "be.pvm").data.tolist() == [[[0x0102, 0xA0B0]]]


def test_pvm_v1_comments_and_hints_override(tmp_path):
    path = tmp_path / "c.pvm"
    path.write_bytes(b"PVM\n# made by hand\n2 2 2\n1\n" + bytes(range(8)))
    vol = open_volume(path, spacing=(1, 2, 3), window=(0, 7))
    assert vol.metadata["header_comments"] == "made by hand"
    assert vol.spacing == (1, 2, 3) and vol.window == (0, 7)
    assert vol.data.ravel().tolist() == list(range(8))


def test_pvm_large_compressed_round_trip_is_exact(tmp_path):
    data = volume((40, 64, 96), "uint16")
    write_pvm(tmp_path / "big.pvm", data, spacing=(1, 1, 2), compress=True, run_length=None)
    assert np.array_equal(open_volume(tmp_path / "big.pvm").data, data)


# ------------------------------------------------------------------------- raw and sidecars

def test_raw_with_hints(tmp_path):
    data = volume((5, 6, 7), "uint16")
    data.astype(">u2").tofile(tmp_path / "v.raw")
    vol = open_volume(tmp_path / "v.raw", dims=(7, 6, 5), dtype="uint16", byte_order="big",
                      spacing=(1, 1, 3))
    assert np.array_equal(vol.data, data) and vol.data.dtype.isnative
    assert vol.spacing == (1, 1, 3)


@pytest.mark.parametrize("dtype, expect", [("uint8", np.uint8), ("uint16", np.uint16),
                                           ("float32", np.float32), ("float64", np.float32),
                                           ("int16", np.uint16), ("int8", np.uint8),
                                           ("int32", np.float32)])
def test_raw_open_scivis_name(tmp_path, dtype, expect):
    data = (volume((4, 5, 6), "float32") * 100).astype(dtype)
    path = tmp_path / f"bonsai_6x5x4_{dtype}.raw"
    data.tofile(path)
    vol = open_volume(path)
    assert vol.dims == (6, 5, 4) and vol.data.dtype == expect
    offset = vol.metadata.get("value_offset", 0)
    assert np.allclose(vol.data.astype(np.float64) - offset, data)
    if dtype in ("uint8", "uint16", "float32"):
        assert isinstance(vol.data, np.memmap)


def test_raw_dat_sidecar(tmp_path):
    data = volume((9, 8, 7), "uint16")
    data.astype(">u2").tofile(tmp_path / "head.raw")
    (tmp_path / "head.dat").write_text(
        "ObjectFileName: head.raw\nTaggedFileName: ---\nResolution: 7 8 9\n"
        "SliceThickness: 0.5 0.5 1.25\nFormat: USHORT\nByteOrder: BigEndian\nObjectModel: I\n")
    for target in ("head.dat", "head.raw"):  # the .dat itself, or the raw it describes
        vol = open_volume(tmp_path / target)
        assert np.array_equal(vol.data, data)
        assert vol.spacing == (0.5, 0.5, 1.25)
        assert vol.metadata["format"] == "dat"


def test_raw_nhdr_sidecar_found_from_the_raw(tmp_path):
    data = volume((4, 4, 6), "float32")
    data.tofile(tmp_path / "data.raw")
    (tmp_path / "other_name.nhdr").write_text(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 6 4 4\nspacings: 1 2 3\n"
        "endian: little\nencoding: raw\ndata file: data.raw\n")
    vol = open_volume(tmp_path / "data.raw")
    assert np.array_equal(vol.data, data) and vol.spacing == (1, 2, 3)
    assert vol.metadata["format"] == "nrrd"


def test_raw_tu_wien_binary_dat(tmp_path):
    data = volume((3, 4, 5), "uint16") >> 4  # 12-bit data in 16-bit voxels
    (tmp_path / "beetle.dat").write_bytes(np.array([5, 4, 3], "<u2").tobytes()
                                          + data.astype("<u2").tobytes())
    vol = open_volume(tmp_path / "beetle.dat")
    assert vol.dims == (5, 4, 3) and np.array_equal(vol.data, data)


# ------------------------------------------------------------------------------------ NRRD

@pytest.mark.parametrize("encoding", ["raw", "gzip", "bzip2", "ascii"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
@pytest.mark.parametrize("endian", ["little", "big"])
@pytest.mark.parametrize("detached", [False, True])
def test_nrrd_round_trip_with_pynrrd(tmp_path, encoding, dtype, endian, detached):
    nrrd = pytest.importorskip("nrrd")
    data = volume((5, 6, 7), dtype)
    path = tmp_path / ("v.nhdr" if detached else "v.nrrd")
    header = {"encoding": encoding, "endian": endian, "spacings": [0.5, 1.0, 2.0]}
    nrrd.write(str(path), data, header, detached_header=detached, index_order="C")
    vol = open_volume(path)
    offset = vol.metadata.get("value_offset", 0)
    assert np.array_equal(vol.data.astype(np.int64) - offset, data.astype(np.int64)) \
        if dtype != "float32" else np.allclose(vol.data, data, rtol=1e-6)
    assert vol.spacing == (0.5, 1.0, 2.0)
    assert vol.metadata["format"] == "nrrd" and vol.metadata["encoding"] == encoding
    if encoding == "raw" and dtype in ("uint8", "uint16", "float32") and endian == "little":
        assert isinstance(vol.data, np.memmap)


def test_nrrd_space_directions_give_spacing(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    data = volume((3, 4, 5), "uint8")
    header = {"space": "left-posterior-superior",
              "space directions": np.array([[0.0, 0.7, 0.0], [0.7, 0.0, 0.0], [0, 0, 3.0]]),
              "space origin": [1.0, 2.0, 3.0]}
    nrrd.write(str(tmp_path / "d.nrrd"), data, header, index_order="C")
    vol = open_volume(tmp_path / "d.nrrd")
    assert np.allclose(vol.spacing, (0.7, 0.7, 3.0))
    assert vol.metadata["space"] == "left-posterior-superior"


def test_nrrd_handwritten_skips_and_key_values(tmp_path):
    data = volume((2, 3, 4), "uint16")
    (tmp_path / "d.bin").write_bytes(b"junk line\n" + b"\0" * 5 + data.astype(">u2").tobytes())
    (tmp_path / "d.nhdr").write_text(
        "NRRD0005\n# a comment\ntype: unsigned short\ndimension: 3\nsizes: 4 3 2\n"
        "endian: big\nencoding: raw\nline skip: 1\nbyte skip: 5\nmodality:=CT\n"
        "data file: d.bin\n")
    vol = open_volume(tmp_path / "d.nhdr")
    assert np.array_equal(vol.data, data)
    assert vol.metadata["key_values"] == {"modality": "CT"}
    (tmp_path / "e.nhdr").write_text(
        "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 4 3 2\nendian: big\nencoding: raw\n"
        "byte skip: -1\ndata file: d.bin\n")
    _expect_error(tmp_path / "e.nhdr", "counts from the end of the file")  # only on request
    assert np.array_equal(open_volume(tmp_path / "e.nhdr", allow_external_data=True).data, data)


def test_nrrd_gzip_attached_byte_swaps_in_place(tmp_path):
    data = volume((3, 4, 5), "uint16")
    header = b"NRRD0004\ntype: uint16\ndimension: 3\nsizes: 5 4 3\nendian: big\n" \
             b"encoding: gzip\n\n"
    body = gzip.compress(data.astype(">u2").tobytes()[:20]) + \
        gzip.compress(data.astype(">u2").tobytes()[20:])  # two gzip members
    (tmp_path / "g.nrrd").write_bytes(header + body)
    vol = open_volume(tmp_path / "g.nrrd")
    assert np.array_equal(vol.data, data) and vol.data.dtype.isnative


# ------------------------------------------------------------------------------- MetaImage

@pytest.mark.parametrize("suffix", [".mhd", ".mha"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("compressed", [False, True])
def test_metaimage_round_trip(tmp_path, suffix, dtype, big_endian, compressed):
    data = volume((6, 5, 4), dtype)
    path = tmp_path / f"v{suffix}"
    write_metaimage(path, data, spacing=(0.25, 0.5, 4.0), big_endian=big_endian,
                    compressed=compressed)
    vol = open_volume(path)
    offset = vol.metadata.get("value_offset", 0)
    assert np.array_equal(vol.data.astype(np.float64) - offset, data.astype(np.float64))
    assert vol.spacing == (0.25, 0.5, 4.0) and vol.metadata["format"] == "metaimage"
    if not compressed and not big_endian and dtype != "int16":
        assert isinstance(vol.data, np.memmap)


def test_metaimage_header_size(tmp_path):
    data = volume((3, 4, 5), "uint8")
    write_metaimage(tmp_path / "h.mhd", data, header_size=100)
    assert np.array_equal(open_volume(tmp_path / "h.mhd").data, data)
    text = (tmp_path / "h.mhd").read_text().replace("HeaderSize = 100", "HeaderSize = -1")
    (tmp_path / "h.mhd").write_text(text)
    _expect_error(tmp_path / "h.mhd", "HeaderSize -1 counts from the end")  # only on request
    assert np.array_equal(open_volume(tmp_path / "h.mhd", allow_external_data=True).data, data)


# ---------------------------------------------------------------------------- image stacks

@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
def test_multipage_tiff(tmp_path, dtype):
    tifffile = pytest.importorskip("tifffile")
    data = volume((6, 7, 8), dtype)
    tifffile.imwrite(tmp_path / "s.tif", data, imagej=dtype != "float32",
                     photometric="minisblack",
                     resolution=(1 / 0.5, 1 / 0.5), metadata={"spacing": 2.0, "unit": "um"})
    vol = open_volume(tmp_path / "s.tif")
    assert np.array_equal(vol.data, data)
    assert isinstance(vol.data, np.memmap)
    assert vol.metadata["format"] == "tiff"
    if dtype != "float32":
        assert np.allclose(vol.spacing, (0.5, 0.5, 2.0))


def test_compressed_tiff_and_rgb_pages(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = volume((3, 8, 9), "uint16")
    tifffile.imwrite(tmp_path / "z.tif", data, compression="zlib", photometric="minisblack")
    assert np.array_equal(open_volume(tmp_path / "z.tif").data, data)
    rgb = np.stack([data, data, data], axis=-1)
    tifffile.imwrite(tmp_path / "rgb.tif", rgb, photometric="rgb")
    vol = open_volume(tmp_path / "rgb.tif")
    assert vol.dims == (9, 8, 3) and np.abs(vol.data.astype(int) - data).max() <= 1


def _write_png(path: Path, img: np.ndarray) -> None:
    import OpenImageIO as oiio  # noqa: N813 (its documented name)

    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 1, str(img.dtype))
    assert out.open(str(path), spec)
    assert out.write_image(img[..., None])  # (h, w) arrays are misread: give (h, w, 1)
    out.close()


@pytest.mark.parametrize("kind", ["tif", "png"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
def test_numbered_slices_sort_naturally(tmp_path, kind, dtype):
    tifffile = pytest.importorskip("tifffile")
    data = volume((12, 5, 6), dtype)
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in RNG.permutation(len(data)):  # written in shuffled order; 2 must precede 10
        name = folder / f"img_{k}.{kind}"
        if kind == "tif":
            tifffile.imwrite(name, data[k])
        else:
            _write_png(name, data[k])
    (folder / "notes.txt").write_text("not a slice")
    vol = open_volume(folder)
    assert np.array_equal(vol.data, data)
    assert vol.metadata["format"] == "stack" and vol.metadata["slices"] == 12
    pattern = open_volume(str(folder / f"img_*.{kind}"))
    assert np.array_equal(pattern.data, data)
    one = open_volume(folder / f"img_3.{kind}")  # a single image: one slice deep
    assert one.dims == (6, 5, 1) and np.array_equal(one.data[0], data[3])


def test_float_tiff_slices(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    data = volume((3, 4, 5), "float32")
    for k in range(3):
        tifffile.imwrite(tmp_path / f"f{k:03d}.tiff", data[k])
    assert np.array_equal(open_volume(tmp_path).data, data)


# ----------------------------------------------------------------------------------- DICOM

def _write_dicom_series(folder: Path, data: np.ndarray, *, slope=1.0, intercept=0.0,
                        spacing=(0.7, 0.8), z0=-50.0, dz=2.5, signed=False, positions=True,
                        oblique=False, shuffle=True, modality="CT", uid=None) -> None:
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(exist_ok=True)
    series = uid or generate_uid()
    if oblique:  # rows/columns tilted about x: the normal is (0, -sin, cos)
        a = np.deg2rad(20)
        iop = [1, 0, 0, 0, np.cos(a), np.sin(a)]
        normal = np.cross(iop[:3], iop[3:])
    else:
        iop, normal = [1, 0, 0, 0, 1, 0], np.array([0, 0, 1.0])
    order = RNG.permutation(len(data)) if shuffle else range(len(data))
    for k in order:
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID = series
        ds.Modality = modality
        ds.Rows, ds.Columns = data.shape[1:]
        ds.PixelSpacing = [spacing[1], spacing[0]]  # row spacing (y), column spacing (x)
        ds.SliceThickness = dz
        ds.InstanceNumber = int(k) + 1
        if positions:
            ds.ImageOrientationPatient = [float(v) for v in iop]
            ds.ImagePositionPatient = [float(v) for v in np.array([10, 20, 0]) +
                                       (z0 + dz * k) * normal]
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit = 15
        ds.PixelRepresentation = 1 if signed else 0
        if (slope, intercept) != (1.0, 0.0):
            ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.PixelData = data[k].astype("<i2" if signed else "<u2").tobytes()
        ds.save_as(folder / f"IM{k:04d}.dcm", enforce_file_format=True)


def test_dicom_ct_series_in_hounsfield_units(tmp_path):
    pytest.importorskip("pydicom")
    raw = volume((9, 6, 5), "uint16") // 20
    _write_dicom_series(tmp_path / "ct", raw, slope=1.0, intercept=-1024.0)
    (tmp_path / "ct" / "README.txt").write_text("not DICOM")
    vol = open_volume(tmp_path / "ct")
    assert vol.data.dtype == np.float32
    assert np.array_equal(vol.data, raw.astype(np.float32) - 1024)
    assert np.allclose(vol.spacing, (0.7, 0.8, 2.5))
    assert vol.metadata["format"] == "dicom" and vol.metadata["units"] == "HU"
    single = open_volume(tmp_path / "ct" / "IM0003.dcm")  # one file: its whole series
    assert np.array_equal(single.data, vol.data)


def test_dicom_oblique_signed_and_scaled(tmp_path):
    pytest.importorskip("pydicom")
    raw = volume((7, 4, 6), "int16") // 10
    _write_dicom_series(tmp_path / "ob", raw, slope=0.5, intercept=10, signed=True,
                        oblique=True, dz=1.5)
    vol = open_volume(tmp_path / "ob")
    assert np.allclose(vol.data, raw * 0.5 + 10)
    assert np.allclose(vol.spacing, (0.7, 0.8, 1.5))


def test_dicom_unsigned_unscaled_stays_uint16(tmp_path):
    pytest.importorskip("pydicom")
    raw = volume((4, 5, 6), "uint16")
    _write_dicom_series(tmp_path / "u", raw, modality="MR", positions=False)
    vol = open_volume(tmp_path / "u")  # no positions: sorted by InstanceNumber
    assert vol.data.dtype == np.uint16 and np.array_equal(vol.data, raw)
    assert vol.spacing[2] == 2.5  # from SliceThickness


def _two_series(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """A folder of two series: a_IM*.dcm (5 slices, described "head") and IM*.dcm (2)."""
    pydicom = pytest.importorskip("pydicom")
    big, small = volume((5, 4, 4), "uint16"), volume((2, 4, 4), "uint16")
    _write_dicom_series(folder, big)
    for f in folder.iterdir():
        f.rename(f.with_name("a_" + f.name))
    for f in folder.iterdir():
        ds = pydicom.dcmread(f)
        ds.SeriesDescription = "head"
        ds.save_as(f)
    _write_dicom_series(folder, small)
    return big, small


def test_a_folder_of_two_dicom_series_names_both_and_a_file_picks_one(tmp_path):
    big, small = _two_series(tmp_path / "m")
    message = _expect_error(tmp_path / "m", "2 DICOM series", "'head'", "5 file(s)", "2 file(s)",
                            "a_IM0000.dcm", "IM0000.dcm", "Open one file")
    assert "\n" not in message
    with pytest.raises(VolumeFormatError, match="2 DICOM series"):
        read_header(tmp_path / "m")
    assert np.array_equal(open_volume(tmp_path / "m" / "a_IM0003.dcm").data, big)
    assert np.array_equal(open_volume(tmp_path / "m" / "IM0001.dcm").data, small)


def test_a_folder_of_a_dicom_series_and_tiff_slices_names_both(tmp_path):
    pytest.importorskip("pydicom")
    tifffile = pytest.importorskip("tifffile")

    raw = volume((3, 4, 4), "uint16")
    _write_dicom_series(tmp_path / "f", raw)
    tifffile.imwrite(tmp_path / "f" / "stack.tif", volume((6, 5, 4), "uint8"), photometric="minisblack")
    _expect_error(tmp_path / "f", "DICOM (3 file(s)", "TIFF (1 file(s), e.g. stack.tif)", "Open one")
    with pytest.raises(VolumeFormatError, match="more than one kind"):
        read_header(tmp_path / "f")
    assert np.array_equal(open_volume(tmp_path / "f" / "IM0001.dcm").data, raw)  # a file is unambiguous
    assert open_volume(tmp_path / "f" / "stack.tif").dims == (4, 5, 6)
    # DICOM files without a suffix are found by their bytes, beside PNG slices
    for f in (tmp_path / "f").glob("IM*.dcm"):
        f.rename(f.with_suffix(""))
    (tmp_path / "f" / "stack.tif").unlink()
    tifffile.imwrite(tmp_path / "f" / "b.tif", volume((1, 4, 5), "uint8")[0])
    (tmp_path / "f" / "c.png").write_bytes(b"\x89PNG\r\n\x1a\n")  # told apart by suffix: not read
    _expect_error(tmp_path / "f", "DICOM (3 file(s)", "TIFF (1 file(s)", "PNG (1 file(s), e.g. c.png)")


def test_volume_sources_count_a_dicom_series_once(tmp_path):
    big, small = _two_series(tmp_path / "m")
    every = sorted((tmp_path / "m").iterdir())
    assert len(every) == 7
    other = tmp_path / "other.raw"
    other.write_bytes(b"\0" * 8)
    chosen = [every[3], *every, str(other), "builtin:tori"]
    sources = volume_sources(chosen)
    assert sources == [every[3], every[0], str(other), "builtin:tori"]  # the big series, then the small
    assert {open_volume(s).dims for s in sources[:2]} == {(4, 4, 5), (4, 4, 2)}


# ---------------------------------------------------------------------------------- OpenVDB

def test_openvdb_grid_densified(tmp_path):
    vdb = find_openvdb()
    if vdb is None:
        pytest.skip("the openvdb module is not importable (comes with Blender/bpy)")
    dense = np.zeros((10, 12, 14), np.float32)  # (x, y, z), as openvdb indexes
    dense[2:7, 3:9, 4:12] = RNG.random((5, 6, 8), dtype=np.float32) + 0.5
    grid = vdb.FloatGrid()
    grid.copyFromArray(dense, ijk=(-5, 0, 7))
    grid.name = "density"
    grid.transform = vdb.createLinearTransform([[0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 2, 0],
                                                [0, 0, 0, 1]])
    other = vdb.FloatGrid()
    other.name = "temperature"
    vdb.write(str(tmp_path / "smoke.vdb"), grids=[other, grid])
    vol = open_volume(tmp_path / "smoke.vdb")
    assert vol.dims == (5, 6, 8)
    assert np.array_equal(vol.data, dense[2:7, 3:9, 4:12].transpose(2, 1, 0))
    assert vol.spacing == (0.5, 0.5, 2.0)
    assert vol.metadata["grid"] == "density" and vol.metadata["index_min"] == [-3, 3, 11]


# ------------------------------------------------------------------------------- bad input

def _expect_error(path, *words, **hints):
    with pytest.raises(VolumeFormatError) as info:
        open_volume(path, **hints)
    message = str(info.value)
    assert Path(info.value.path).name in message
    for word in words:
        assert word in message, message
    return message


def test_bad_input_each_raises_one_clear_error(tmp_path):
    data = volume((4, 5, 6), "uint8")
    write_pvm(tmp_path / "t.pvm", data)
    blob = (tmp_path / "t.pvm").read_bytes()
    (tmp_path / "truncated.pvm").write_bytes(blob[:-50])
    _expect_error(tmp_path / "truncated.pvm", "truncated.pvm", "truncated")
    write_pvm(tmp_path / "c.pvm", data, compress="v3d")
    dds_blob = (tmp_path / "c.pvm").read_bytes()
    (tmp_path / "cut.pvm").write_bytes(dds_blob[: len(dds_blob) // 2])
    _expect_error(tmp_path / "cut.pvm", "DDS stream ends before the data is complete")
    (tmp_path / "noise.pvm").write_bytes(b"DDS v3d\n" + RNG.bytes(300))
    _expect_error(tmp_path / "noise.pvm", "noise.pvm")
    (tmp_path / "bad.pvm").write_bytes(b"PVM7\n1 1 1\n1\n\0")
    _expect_error(tmp_path / "bad.pvm", "not a PVM file")
    (tmp_path / "zero.pvm").write_bytes(b"PVM2\n0 4 4\n1 1 1\n1\n")
    _expect_error(tmp_path / "zero.pvm", "absurd dims")
    (tmp_path / "comp.pvm").write_bytes(b"PVM2\n1 1 1\n1 1 1\n4\n\0\0\0\0")
    _expect_error(tmp_path / "comp.pvm", "bytes per voxel")

    data.tofile(tmp_path / "v.raw")
    _expect_error(tmp_path / "v.raw", "size mismatch", dims=(4, 5, 5), dtype="uint8")
    _expect_error(tmp_path / "v.raw", "truncated", dims=(4, 5, 6), dtype="uint16")
    _expect_error(tmp_path / "v.raw", "unknown dtype", dims=(6, 5, 4), dtype="uint12")
    _expect_error(tmp_path / "v.raw", "give dims and dtype")
    _expect_error(tmp_path / "t.pvm", "dims 4x4x4 were given", dims=(4, 4, 4))
    (tmp_path / "v.xyz").write_bytes(b"hello")
    _expect_error(tmp_path / "v.xyz", "unknown volume format", "'.xyz'")
    _expect_error(tmp_path / "missing.nrrd", "no such file")

    (tmp_path / "empty").mkdir()
    _expect_error(tmp_path / "empty", "empty folder")
    _expect_error(str(tmp_path / "empty" / "*.png"), "no TIFF or PNG slices match")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    import tifffile

    tifffile.imwrite(mixed / "s1.tif", np.zeros((4, 4), np.uint8))
    tifffile.imwrite(mixed / "s2.tif", np.zeros((4, 5), np.uint8))
    _expect_error(mixed, "s2.tif", "mixed slices")

    (tmp_path / "h.nrrd").write_bytes(b"NRRD0004\ntype: quaternion\ndimension: 3\n\n")
    _expect_error(tmp_path / "h.nrrd", "unknown voxel type")
    header = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 5 6\nencoding: gzip\n\n"
    (tmp_path / "g.nrrd").write_bytes(header + gzip.compress(data.tobytes())[:40])
    _expect_error(tmp_path / "g.nrrd", "g.nrrd")
    write_metaimage(tmp_path / "m.mhd", data)
    (tmp_path / "m.raw").write_bytes((tmp_path / "m.raw").read_bytes()[:-1])
    _expect_error(tmp_path / "m.mhd", "m.raw", "truncated")


def test_dicom_mixed_slice_sizes(tmp_path):
    pytest.importorskip("pydicom")
    uid = "1.2.3.4.5"
    _write_dicom_series(tmp_path / "d", volume((3, 4, 4), "uint16"), uid=uid, z0=0)
    _write_dicom_series(tmp_path / "e", volume((1, 5, 4), "uint16"), uid=uid, z0=100)
    shutil.move(tmp_path / "e" / "IM0000.dcm", tmp_path / "d" / "IM9999.dcm")
    _expect_error(tmp_path / "d", "mixed slice sizes")


# ---------------------------------------------------------------------------------- memory

def _peak_while(fn):
    tracemalloc.start()
    try:
        result = fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak


def test_512x512x361_16bit_loads_with_at_most_one_copy(tmp_path):
    """Big-endian 16-bit PVM: the byte swap is the one copy; little-endian raw: none."""
    shape = (361, 512, 512)
    data = np.empty(shape, dtype=np.uint16)
    data[:] = np.arange(512, dtype=np.uint16)[None, None, :] * 97
    data[::7] += 3
    final = data.nbytes
    write_pvm(tmp_path / "ct.pvm", data, spacing=(0.5, 0.5, 1.0), version=3)
    vol, peak = _peak_while(lambda: read_pvm(tmp_path / "ct.pvm"))
    assert vol.data.dtype == np.uint16 and vol.data.dtype.isnative
    assert peak >= final  # the measure sees NumPy's allocations: the swapped copy is one
    assert peak < 1.05 * final + (8 << 20), f"peak {peak / final:.2f}x the volume"
    assert np.array_equal(vol.data[::60], data[::60])
    del vol
    data.tofile(tmp_path / "ct_512x512x361_uint16.raw")
    del data
    vol, peak = _peak_while(lambda: open_volume(tmp_path / "ct_512x512x361_uint16.raw",
                                                window=(0, 50000)))
    assert isinstance(vol.data, np.memmap)
    assert peak < 8 << 20, f"peak {peak >> 20} MiB for a memory-mapped raw file"


def test_uncompressed_formats_are_memory_mapped(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    data = volume((8, 9, 10), "uint16")
    write_pvm(tmp_path / "a.pvm", volume((8, 9, 10), "uint8"))
    nrrd.write(str(tmp_path / "b.nrrd"), data, {"encoding": "raw", "endian": "little"},
               index_order="C")
    write_metaimage(tmp_path / "c.mhd", data)
    for name in ("a.pvm", "b.nrrd", "c.mhd"):
        vol = open_volume(tmp_path / name)
        assert isinstance(vol.data, np.memmap), name
        base = vol.data
        while not isinstance(base, np.memmap) and base is not None:
            base = base.base
        assert base is not None
