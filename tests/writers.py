"""Writers and encoders the tests use to make files: PVM (with the DDS encoder), MetaImage.

VolRay only reads volumes; these live here so that the runtime modules stay readers.
"""

from __future__ import annotations

import os
import time
import zlib
from pathlib import Path

import numpy as np

from core.io.dds import INTERLEAVE, MAGIC_V3D, MAGIC_V3E, decode, decode_head


def interleave(data: np.ndarray, skip: int, block: int = 0) -> np.ndarray:
    """The writer's side of :func:`deinterleave`."""
    if skip == 1:
        return data
    chunk = skip * block if block else data.size
    return np.concatenate([data[base + k:base + chunk:skip]
                           for base in range(0, data.size, chunk) for k in range(skip)])



_BITLEN = np.array([int(v).bit_length() for v in range(256)], dtype=np.uint8)


def _pack(acc: np.ndarray, bit: np.ndarray, val: np.ndarray, width: np.ndarray) -> None:
    """Add fields of at most 8 bits (MSB first) at the given bit positions into ``acc``."""
    x = val.astype(np.uint32) << (16 - (bit & 7) - width).astype(np.uint32)
    q = bit >> 3
    np.add.at(acc, q, x >> 8)  # fields never overlap, so adding them is OR-ing them
    np.add.at(acc, q + 1, x & 255)


def dds_encode(payload: bytes | np.ndarray, skip: int = 1, strip: int = 1,
           run_length: int | None = 32, v3e: bool | None = None) -> bytes:
    """A simple DDS writer: runs of ``run_length`` deltas, each coded at its widest delta's
    width, or with ``run_length=None`` greedy runs that break wherever the width changes.

    It compresses worse than The Volume Library's encoder but writes a valid stream that
    :func:`decode` (and the reference decoder) read back exactly. v3e (chunked interleave)
    is chosen for payloads over 2^24 bytes, as the reference writer does.
    """
    if not 1 <= skip <= 4 or not 1 <= strip <= 65536:
        raise ValueError("skip must be 1..4 and strip 1..65536")
    if run_length is not None and not 1 <= run_length <= 127:
        raise ValueError("run_length must be 1..127")
    data = np.frombuffer(payload, dtype=np.uint8) if not isinstance(payload, np.ndarray) \
        else np.ascontiguousarray(payload).view(np.uint8).reshape(-1)
    if v3e is None:
        v3e = data.size > INTERLEAVE
    stream = interleave(data, skip, INTERLEAVE if v3e else 0)
    diff = np.diff(stream, prepend=np.uint8(0))  # D[i] = out[i] - out[i-1], mod 256
    d = diff.copy()
    if strip > 1:
        d[strip + 1:] -= diff[1:-strip]  # d[i] = D[i] - D[i-strip] for i > strip
    s = d.view(np.int8)
    need = _BITLEN[np.where(s < 0, ~s, s).view(np.uint8)] + np.uint8(1)
    need[need < 2] = 2
    need[s == 0] = 0
    total = d.size
    if run_length is None:  # a new run wherever the width changes, and every 127 values
        seg = np.concatenate([[0], np.flatnonzero(need[1:] != need[:-1]) + 1])
        seg_len = np.diff(np.append(seg, total))
        pieces = -(-seg_len // 127)
        first = np.repeat(np.cumsum(pieces) - pieces, pieces)
        starts = np.repeat(seg, pieces) + 127 * (np.arange(first.size) - first)
    else:
        starts = np.arange(0, total, run_length)
    n = np.diff(np.append(starts, total))
    b = np.maximum.reduceat(need, starts).astype(np.int64) if total else n
    head_bit = 18 + np.concatenate([[0], np.cumsum(10 + n * b)[:-1]]).astype(np.int64)
    end_bit = int(head_bit[-1] + 10 + n[-1] * b[-1]) if n.size else 18
    acc = np.zeros((end_bit + 7) // 8 + 4, dtype=np.uint32)  # + the end header: zeros
    _pack(acc, np.array([0, 2, 10]), np.array([skip - 1, (strip - 1) >> 8, (strip - 1) & 255]),
          np.array([2, 8, 8]))
    _pack(acc, head_bit, n, np.full(n.size, 7))
    _pack(acc, head_bit + 7, np.where(b == 0, 0, b - 1), np.full(n.size, 3))
    itype = np.int32 if end_bit < (1 << 31) else np.int64
    bw = np.repeat(b.astype(np.uint8), n)
    # value i of run r sits at head_bit[r] + 10 + (i - starts[r]) * b[r]; in a width-0 run
    # every delta is 0, so its fields are 0 bits of value 0 and add nothing
    vbit = np.repeat((head_bit + 10 - starts * b).astype(itype), n)
    vbit += np.arange(total, dtype=itype) * bw
    half = np.array([0, 1, 2, 4, 8, 16, 32, 64, 128], dtype=np.int16)
    _pack(acc, vbit, s + half[bw], bw)
    body = acc[:-2].astype(np.uint8)
    return (MAGIC_V3E if v3e else MAGIC_V3D) + body.tobytes()


def decode_speedup(nbytes: int = 1 << 24, head_bytes: int = 1 << 15, rounds: int = 3,
                   run_length: int | None = 12, seed: int = 0) -> tuple[float, float]:
    """(seconds to decode a DDS stream of an ``nbytes`` payload, how many times faster per
    byte that is than reading the stream bit by bit as PVM.md section 2 does).

    The payload is a smooth 8-bit ramp plus noise (3 to 5-bit deltas), rows of 256 bytes,
    coded in runs of 12 deltas: about what The Volume Library writes for noisy data (Bucky.pvm
    averages 12 a run), so the decoder has many run headers to find (1.4 million here). The
    bit-by-bit reader (core.io.dds.decode_head) decodes the first ``head_bytes``; the two are
    timed in turn, ``rounds`` times, best of each, so a loaded machine slows both alike.
    """
    rng = np.random.default_rng(seed)
    rows = -(-nbytes // 256)
    ramp = (np.arange(rows, dtype=np.int32) * 3 // 256)[:, None] + np.arange(256) // 4
    noise = rng.integers(-3, 4, size=(rows, 256), dtype=np.int32)
    payload = ((ramp + noise + 64) % 256).astype(np.uint8).reshape(-1)[:nbytes]
    blob = dds_encode(payload, skip=1, strip=256, run_length=run_length)
    fast = slow = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        out = decode(blob)
        fast = min(fast, time.perf_counter() - t0)
        t0 = time.perf_counter()
        head = decode_head(blob, head_bytes)
        slow = min(slow, time.perf_counter() - t0)
    if not np.array_equal(out, payload) or head != payload[:head_bytes].tobytes():
        raise AssertionError("DDS round trip failed")
    return fast, (slow / head_bytes) / (fast / nbytes)


def write_pvm(path: str | os.PathLike, data: np.ndarray,
              spacing: tuple[float, float, float] = (1.0, 1.0, 1.0), version: int = 3,
              compress: bool | str = False, description: str = "", courtesy: str = "",
              parameter: str = "", comment: str = "", run_length: int | None = 32) -> None:
    """Write (nz, ny, nx) uint8 or uint16 voxels as PVM (``version`` 1, 2 or 3).

    ``compress``: False, True (v3e above 2^24 bytes, else v3d, as the reference writer does),
    "v3d" or "v3e". 16-bit voxels are stored big-endian. The compressor is
    :func:`dds_encode`, simpler than the reference one.
    """
    data = np.asarray(data)
    if data.ndim != 3 or data.dtype not in (np.uint8, np.uint16):
        raise ValueError("write_pvm takes a 3D uint8 or uint16 array (nz, ny, nx)")
    d, h, w = data.shape
    comps = data.dtype.itemsize
    if version == 1:
        header = f"PVM\n{w} {h} {d}\n{comps}\n"
    elif version in (2, 3):
        sx, sy, sz = (repr(float(v)) for v in spacing)
        header = f"PVM{version}\n{w} {h} {d}\n{sx} {sy} {sz}\n{comps}\n"
    else:
        raise ValueError("version must be 1, 2 or 3")
    body = np.ascontiguousarray(data, dtype=">u2" if comps == 2 else np.uint8)
    tail = b""
    if version == 3:
        tail = b"".join(s.encode("utf-8") + b"\0"
                        for s in (description, courtesy, parameter, comment))
    with open(path, "wb") as fh:
        if not compress:
            fh.write(header.encode("ascii"))
            fh.write(memoryview(body).cast("B"))
            fh.write(tail)
            return
        payload = np.concatenate([np.frombuffer(header.encode("ascii"), np.uint8),
                                  body.reshape(-1).view(np.uint8),
                                  np.frombuffer(tail, np.uint8)])
        v3e = None if compress is True else compress == "v3e"
        fh.write(dds_encode(payload, skip=comps, strip=w, run_length=run_length, v3e=v3e))


def write_metaimage(path: str | os.PathLike, data: np.ndarray,
                    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
                    big_endian: bool = False, header_size: int = 0,
                    compressed: bool = False) -> None:
    """Write (nz, ny, nx) voxels as .mha (data inside) or .mhd + .raw, for tests and tools."""
    path = Path(path)
    data = np.asarray(data)
    names = {"u1": "MET_UCHAR", "i1": "MET_CHAR", "u2": "MET_USHORT", "i2": "MET_SHORT",
             "u4": "MET_UINT", "i4": "MET_INT", "f4": "MET_FLOAT", "f8": "MET_DOUBLE"}
    key = data.dtype.kind + str(data.dtype.itemsize)
    if key not in names or data.ndim != 3:
        raise ValueError(f"cannot write {data.dtype} {data.shape} as MetaImage")
    d, h, w = data.shape
    body = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder(">" if big_endian else "<"))
    blob = zlib.compress(body.tobytes()) if compressed else body.tobytes()
    local = path.suffix.lower() == ".mha"
    raw_name = path.with_suffix(".raw").name
    lines = ["ObjectType = Image", "NDims = 3", f"DimSize = {w} {h} {d}",
             f"ElementType = {names[key]}",
             "ElementSpacing = " + " ".join(repr(float(v)) for v in spacing),
             f"BinaryDataByteOrderMSB = {big_endian}"]
    if compressed:
        lines += ["CompressedData = True", f"CompressedDataSize = {len(blob)}"]
    if header_size:
        lines.append(f"HeaderSize = {header_size}")
    lines.append(f"ElementDataFile = {'LOCAL' if local else raw_name}")
    header = ("\n".join(lines) + "\n").encode("ascii")
    pad = b"\0" * max(header_size, 0)
    if local:
        path.write_bytes(header + pad + blob)
    else:
        path.write_bytes(header)
        path.with_suffix(".raw").write_bytes(pad + blob)


def write_dicom_frames(path: Path, data: np.ndarray) -> bytes:
    """Write (nz, ny, nx) uint16 voxels as one multi-frame DICOM file; returns its bytes."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.SeriesInstanceUID, ds.Modality = generate_uid(), "CT"
    ds.Rows, ds.Columns = data.shape[1:]
    ds.NumberOfFrames = data.shape[0]
    ds.PixelSpacing, ds.SliceThickness = [1.0, 1.0], 2.0
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit, ds.PixelRepresentation = 15, 0
    ds.PixelData = data.astype("<u2").tobytes()
    ds.save_as(path, enforce_file_format=True)
    return Path(path).read_bytes()
