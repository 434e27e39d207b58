"""The DDS bit stream of The Volume Library (PVM "DDS v3d" / "DDS v3e"): a fast decoder.

The stream (../shared/docs/PVM.md, section 2) is a sequence of runs, each a 10-bit header
(7-bit count n, 3-bit width code) followed by n deltas of b bits. Decoding has four stages:

1. Find where every run header sits. Each header's position depends on the previous header,
   so this walk is sequential; it is one tight Python loop per *run* (not per byte) over
   precomputed 32-bit windows, about 0.2 us a run. It stays sequential because walks started
   at arbitrary bits need not fall into step with the true one: in the long constant stretches
   of real volumes the headers repeat with period 10, and a misaligned walk never meets it.
2. Extract all deltas at once, vectorised, from 32-bit windows of the stream: a b <= 8 bit
   field starting at any bit lies within one window; flipping its top bit and shifting it
   down arithmetically gives value - 2^(b-1) directly.
3. Undo the prediction with two cumulative sums (uint8 arithmetic wraps mod 256 for free).
4. De-interleave the bytes (PVM.md, section 3).

The encoder the tests use is in tests/writers.py.
"""

from __future__ import annotations

from itertools import repeat

import numpy as np

from ..errors import VolumeFormatError
from ..limits import check_claim

MAGIC_V3D = b"DDS v3d\n"
MAGIC_V3E = b"DDS v3e\n"
INTERLEAVE = 1 << 24  # v3e de-interleaves in chunks of skip * INTERLEAVE bytes

_WIDTH = np.array([0, 2, 3, 4, 5, 6, 7, 8], dtype=np.int64)  # width code c -> bits per delta
# The distance from one run header to the next, for each 10-bit header value; None for n == 0,
# the end of the stream (adding None raises TypeError, which ends the walk without a test).
_JUMP_LIST = [int(10 + (h >> 3) * _WIDTH[h & 7]) if h >= 8 else None for h in range(1024)]
_PAD = 160  # zero bytes after the stream: a header read past the end must yield zeros (n = 0)
_WALK_CHUNK = 1 << 16  # runs per budget check; their Python ints cost 2.3 MiB
_BATCH = 1 << 17  # deltas are extracted this many at a time, so temporaries stay in cache
_COL_BLOCK = 32  # rows per block in the blocked column cumulative sum


def _windows(stream: np.ndarray) -> np.ndarray:
    """Big-endian 32-bit windows starting at every byte of the zero-padded stream.

    The last window is 0xFFFFFFFF: width-0 deltas are pointed at it (see :func:`_deltas`).
    """
    buf = np.zeros(stream.size + _PAD + 4, dtype=np.uint8)
    buf[: stream.size] = stream
    buf[-4:] = 0xFF
    win = np.empty(buf.size - 3, dtype=np.uint32)
    for k in range(4):  # the windows at 4j + k are buf[k:] read as big-endian words
        words = (buf.size - k) // 4
        win[k::4] = buf[k:k + 4 * words].view(">u4")
    return win


def _walk(win: np.ndarray, path: object = "<dds>", start: int = 18) -> np.ndarray:
    """Bit positions of all run headers, from ``start`` to the end-of-stream header.

    After every chunk of runs the bytes they claim (and the positions kept) are checked
    against the memory budget, so a stream claiming gigabytes fails before decoding any.
    """
    view = memoryview(win)  # indexing a memoryview yields Python ints: far cheaper than ndarray
    jump = _JUMP_LIST
    chunks = []
    p = start
    out: list[int] = []
    claimed = kept = 0
    try:
        while True:
            # Python ints cost 36 bytes each in a list: hand them to NumPy every 2^20 runs
            out = []
            add = out.append
            for _ in repeat(None, _WALK_CHUNK):
                add(p)
                p += jump[(view[p >> 3] >> (22 - (p & 7))) & 1023]
            chunk = np.array(out, dtype=np.int64)
            chunks.append(chunk)
            claimed += int((_heads(win, chunk) >> 3).sum())
            kept += chunk.nbytes
            check_claim(path, claimed, "the DDS stream's payload")
            check_claim(path, win.nbytes + kept, "decoding the DDS stream")
    except TypeError:  # the end-of-stream header (n == 0)
        out.pop()
        chunks.append(np.array(out, dtype=np.int64))
    return chunks[0] if len(chunks) == 1 else np.concatenate(chunks)


def _heads(win: np.ndarray, runs: np.ndarray) -> np.ndarray:
    """The 10-bit run headers at bit positions ``runs``."""
    return ((win[runs >> 3] >> (22 - (runs & 7)).astype(np.uint32)) & 1023).astype(np.int64)


def _deltas(win: np.ndarray, runs: np.ndarray, path: object, pad_to: int = 1,
            scatter: bool | None = None) -> tuple[np.ndarray, int]:
    """The delta of every output byte (uint8, mod 256), from the run header positions.

    Returns a zeroed array padded to a multiple of ``pad_to`` and the true length. Streams
    that are mostly width-0 runs (constant regions) decode only their coded runs and scatter
    them (``scatter``); others decode all runs in order, which needs no scatter.
    """
    head = _heads(win, runs)
    count = head >> 3
    width = _WIDTH[head & 7]
    cum = np.cumsum(count)
    total = int(cum[-1]) if cum.size else 0
    check_claim(path, total, "the DDS stream's payload")
    out = np.zeros(-(-total // pad_to) * pad_to, dtype=np.uint8)
    coded = width > 0
    if scatter is None:
        scatter = int(count[coded].sum()) < total // 2
    if scatter:
        sel = np.flatnonzero(coded)
        runs, count, width, o_start = runs[sel], count[sel], width[sel], (cum - count)[sel]
        cum = np.cumsum(count)
    else:
        o_start = cum - count
    if not runs.size:
        return out, total
    itype = np.uint32 if win.size < (1 << 28) else np.uint64
    ffbit = (win.size - 1) * 8  # window 0xFFFFFFFF: decodes to 0 for a width of 0
    cuts = np.searchsorted(cum, np.arange(_BATCH, int(cum[-1]), _BATCH))
    bounds = np.unique(np.concatenate([[0], cuts, [runs.size]])).tolist()
    ramp = np.arange(1, dtype=itype)
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        n, b = count[lo:hi], width[lo:hi]
        first = cum[lo:hi] - n - (cum[lo - 1] if lo else 0)  # each run's first value, in batch
        m = int(first[-1] + n[-1])
        if m > ramp.size:
            ramp = np.arange(max(m, _BATCH), dtype=itype)
        # value i (in batch) of run r starts at bit runs[r] + 10 + (i - first[r]) * b[r]
        base = np.where(b > 0, runs[lo:hi] + 10 - first * b, ffbit).astype(itype)
        bw = np.repeat(b.astype(np.uint8), n)
        bit = np.repeat(base, n)
        bit += ramp[:m] * bw
        x = win[bit >> 3]
        x <<= (bit & 7).astype(np.uint32)
        x ^= 0x80000000  # value - 2^(b-1) == the field with its top bit flipped, sign-extended
        np.subtract(32, bw, out=bw)
        vals = x.view(np.int32) >> bw  # shifts >= 32 give 0 (NumPy defines them)
        if scatter:
            idx = np.repeat(o_start[lo:hi] - first, n)
            idx += ramp[:m] if itype is np.uint32 else ramp[:m].view(np.int64)
            out[idx] = vals
        else:
            o0 = int(o_start[lo])
            out[o0:o0 + m] = vals
    return out, total


def _unpredict(deltas: np.ndarray, total: int, strip: int) -> np.ndarray:
    """Undo the prediction in place (``deltas`` padded to a multiple of strip * _COL_BLOCK).

    With D[i] = out[i] - out[i-1], the predictor reads D[i] = D[i-strip] + d[i] for i > strip
    and D[i] = d[i] for i <= strip. So D is a cumulative sum down the columns of d laid out in
    rows of ``strip`` bytes -- except that column 0's sums start at row 1 (i = strip), not at
    i = 0 -- and out is the flat cumulative sum of D. (So out is *not* the 2D prefix sum of d:
    the flat predictor's out[i-1] runs on from the end of one row to the start of the next.)
    """
    if strip > 1 and total > strip:
        d0 = deltas[0]
        _cumsum_columns(deltas.reshape(-1, strip))
        deltas.reshape(-1, strip)[1:, 0] -= d0
    out = deltas[:total]
    return np.cumsum(out, dtype=np.uint8, out=out)


def _cumsum_columns(grid: np.ndarray) -> None:
    """In-place cumulative sum down the columns of a (rows, strip) uint8 array.

    np.cumsum(axis=0) walks each column with a large stride and is slow; instead, within
    blocks of _COL_BLOCK rows add row r-1 to row r for all blocks at once, then carry.
    """
    rows, strip = grid.shape
    if rows % _COL_BLOCK:
        np.cumsum(grid, axis=0, dtype=np.uint8, out=grid)
        return
    blocks = grid.reshape(rows // _COL_BLOCK, _COL_BLOCK, strip)
    for r in range(1, _COL_BLOCK):
        blocks[:, r] += blocks[:, r - 1]
    if blocks.shape[0] > 1:
        carry = np.cumsum(blocks[:-1, -1], axis=0, dtype=np.uint8)
        blocks[1:] += carry[:, None, :]


def deinterleave(data: np.ndarray, skip: int, block: int = 0) -> np.ndarray:
    """Undo the byte interleave (PVM.md section 3), in chunks of skip * block bytes if block."""
    if skip == 1:
        return data
    out = np.empty_like(data)
    chunk = skip * block if block else data.size
    for base in range(0, data.size, chunk):
        part = data[base:base + chunk]
        dst = out[base:base + chunk]
        o = 0
        for k in range(skip):
            cnt = len(range(k, part.size, skip))
            dst[k::skip] = part[o:o + cnt]
            o += cnt
    return out


def check_stream(path: object, nbytes: int) -> None:
    """Refuse a stream of ``nbytes`` whose decoding alone (the stream and its 32-bit
    windows) would not fit the memory budget: call it before reading the stream."""
    check_claim(path, 5 * nbytes, "decoding the DDS stream")


def decode_stream(stream: bytes | np.ndarray, path: object = "<dds>",
                  scatter: bool | None = None) -> tuple[np.ndarray, int, int]:
    """Decode a DDS bit stream (without the 8-byte magic) to its still interleaved bytes.

    Returns (bytes, skip, strip). ``scatter`` forces one of the two delta extraction paths
    (tests compare them).
    """
    raw = stream if isinstance(stream, np.ndarray) else np.frombuffer(stream, dtype=np.uint8)
    if raw.size < 3:
        raise VolumeFormatError(path, "corrupt DDS stream: too short to hold its header")
    check_stream(path, raw.size)
    win = _windows(raw)
    head = int(win[0]) >> 14
    skip, strip = (head >> 16) + 1, (head & 0xFFFF) + 1
    runs = _walk(win, path)
    if not runs.size:
        raise VolumeFormatError(path, "corrupt DDS stream: it holds no data")
    deltas, total = _deltas(win, runs, path, strip * _COL_BLOCK, scatter)
    return _unpredict(deltas, total, strip), skip, strip


def decode(blob: bytes | np.ndarray, path: object = "<dds>") -> np.ndarray:
    """Decode a whole DDS file (magic included) to its payload bytes, de-interleaved."""
    raw = blob if isinstance(blob, np.ndarray) else np.frombuffer(blob, dtype=np.uint8)
    head = raw[:8].tobytes()
    if head not in (MAGIC_V3D, MAGIC_V3E):
        raise VolumeFormatError(path, "not a DDS file (no 'DDS v3d' or 'DDS v3e' magic)")
    data, skip, _ = decode_stream(raw[8:], path)
    if skip > 1:
        check_claim(path, 2 * data.size, "the de-interleaved DDS payload")
    return deinterleave(data, skip, INTERLEAVE if head == MAGIC_V3E else 0)


def decode_head(blob: bytes, nbytes: int) -> bytes | None:
    """The first ``nbytes`` payload bytes of a DDS file (magic included), decoded bit by bit
    as PVM.md section 2 reads (cheap for a header's few hundred bytes); None when the stream
    interleaves its bytes (skip > 1): its first payload bytes then lie all over the stream."""
    stream = blob[8:8 + 3 * nbytes + 8]  # a byte costs at most 18 bits (header and delta)
    size = len(stream)
    pos = 0

    def take(n: int) -> int:
        nonlocal pos
        value = 0
        for _ in range(n):  # bits past the end read as 0: n == 0 ends the stream
            byte = stream[pos >> 3] if pos >> 3 < size else 0
            value = value << 1 | (byte >> (7 - (pos & 7))) & 1
            pos += 1
        return value

    skip, strip = take(2) + 1, take(16) + 1
    if skip > 1:
        return None
    out = bytearray()
    while len(out) < nbytes and (n := take(7)):
        code = take(3)
        width = code + 1 if code else 0
        for _ in range(n):
            delta = take(width) - (1 << width) // 2
            i = len(out)
            if strip == 1 or i <= strip:
                value = (out[i - 1] if i else 0) + delta
            else:
                value = out[i - 1] + out[i - strip] - out[i - strip - 1] + delta
            out.append(value % 256)
    return bytes(out[:nbytes])
