"""Issue 11: multi-file NRRD (a printf pattern or LIST) and the header_bytes hint for raw files."""

from __future__ import annotations

import gzip
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.errors import VolumeFormatError
from core.io import open_volume, read_header

ROOT = Path(__file__).resolve().parents[1]
DATA = (np.arange(4 * 5 * 6) * 7 % 65521).astype(np.uint16).reshape(4, 5, 6)


def _header(path: Path, data_file: str, encoding: str = "raw", rest: str = "") -> Path:
    path.write_text("NRRD0004\ntype: uint16\ndimension: 3\nsizes: 6 5 4\nendian: little\n"
                    f"encoding: {encoding}\nspacings: 1 1 2\ndata file: {data_file}\n{rest}")
    return path


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_nrrd_slice_pattern(tmp_path, encoding):
    for k, plane in enumerate(DATA):
        blob = plane.astype("<u2").tobytes()
        (tmp_path / f"slice.{k + 1:03d}").write_bytes(gzip.compress(blob) if encoding == "gzip"
                                                        else blob)
    path = _header(tmp_path / "s.nhdr", "slice.%03d 1 4 1 2", encoding)
    vol = open_volume(path)
    assert np.array_equal(vol.data, DATA) and vol.metadata["data_files"] == 4
    assert read_header(path).claimed_bytes == DATA.nbytes
    descending = _header(tmp_path / "d.nhdr", "slice.%03d 4 1 -1", encoding)
    assert np.array_equal(open_volume(descending).data, DATA[::-1])


def test_nrrd_list_of_slabs_written_by_pynrrd(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    for k in range(2):  # two slabs of two slices, each a detached pynrrd file's data
        nrrd.write(str(tmp_path / f"part{k}.nhdr"), DATA[2 * k:2 * k + 2], {"encoding": "raw",
                   "endian": "little"}, detached_header=True, index_order="C")
    path = _header(tmp_path / "l.nhdr", "LIST 3", rest="part0.raw\npart1.raw\n")
    assert np.array_equal(open_volume(path).data, DATA)


@pytest.mark.parametrize("data_file, words", [
    ("slice.%03d 1 5 1", "range"), ("slice.%s 1 4 1", "one %d"), ("slice.%d%d 1 4 1", "one %d"),
    ("slice.%d 1 4 0", "range"), ("slice.%d 1 2 1", "equal slabs"), ("LIST", "equal slabs")])
def test_nrrd_bad_file_lists(tmp_path, data_file, words):
    path = _header(tmp_path / "b.nhdr", data_file, rest="x.raw\n" if data_file == "LIST" else "")
    with pytest.raises(VolumeFormatError, match=words):
        open_volume(path)


def test_nrrd_listed_files_stay_beside_the_header(tmp_path):
    path = _header(tmp_path / "o.nhdr", "LIST", rest="".join(f"../s{k}\n" for k in range(4)))
    with pytest.raises(VolumeFormatError, match="outside the header's folder"):
        open_volume(path)


def test_raw_header_bytes_hint(tmp_path):
    (tmp_path / "v.raw").write_bytes(b"H" * 100 + DATA.astype("<u2").tobytes())
    vol = open_volume(tmp_path / "v.raw", dims=(6, 5, 4), dtype="uint16", header_bytes=100)
    assert np.array_equal(vol.data, DATA) and vol.metadata["byte_offset"] == 100
    result = subprocess.run([sys.executable, "-m", "core", "info", str(tmp_path / "v.raw"),
                             "--dims", "6", "5", "4", "--dtype", "uint16", "--header-bytes",
                             "100", "--range", "--json"], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert '"range": [0.0, ' in result.stdout
