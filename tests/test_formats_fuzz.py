"""Fuzzing: truncated and bit-flipped PVM, DDS, NRRD and MetaImage files raise nothing but
VolumeFormatError (or open as some volume), from the readers and from open_volume."""

from __future__ import annotations

import gzip
import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import VolumeFormatError
from core.io import open_volume
from core.io.metaimage import read_metaimage
from core.io.nrrd import read_nrrd
from core.io.pvm import read_pvm
from core.volume import Volume
from tests.writers import write_metaimage, write_pvm

FUZZ = settings(max_examples=150, deadline=None, database=None,  # no .hypothesis/ in the repo
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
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
    out["nrrd_txt"] = (head.format("ascii").encode() +
                       " ".join(map(str, data.ravel()[:60])).encode(), ".nrrd")
    write_metaimage(root / "m.mha", data, spacing=(1, 1, 2), compressed=True)
    out["mha_z"] = ((root / "m.mha").read_bytes(), ".mha")
    write_metaimage(root / "r.mha", data, spacing=(1, 1, 2))
    out["mha"] = ((root / "r.mha").read_bytes(), ".mha")
    return out


def _mutate(blob: bytes, cut: float, flips: list[int]) -> bytes:
    data = bytearray(blob[: max(0, int(len(blob) * cut))])
    for f in flips:
        if data:
            data[f % len(data)] ^= 1 << (f // len(data) % 8) if len(data) else 0
    return bytes(data)


def _check(reader, path: Path) -> None:
    """Only VolumeFormatError, raised by the reader itself: open_volume's safety net (which
    wraps anything else and chains it as __cause__) must not have been needed."""
    for fn in (reader, open_volume):
        try:
            vol = fn(path)
        except VolumeFormatError as exc:
            assert path.name in str(exc)
            assert exc.__cause__ is None, f"a reader let {exc.__cause__!r} escape"
            continue
        assert isinstance(vol, Volume) and vol.data.ndim == 3  # some volume: acceptable


mutations = dict(cut=st.one_of(st.just(1.0), st.floats(0.0, 1.0)),
                 flips=st.lists(st.integers(0, 1 << 20), max_size=6))


@FUZZ
@given(kind=st.sampled_from(["pvm3", "pvm1", "pvm2_16", "dds", "dds_16"]), **mutations)
def test_fuzz_pvm(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    path = tmp_path / f"f{next(_names)}{suffix}"
    path.write_bytes(_mutate(blob, cut, flips))
    _check(read_pvm, path)


@FUZZ
@given(kind=st.sampled_from(["nrrd_raw", "nrrd_gz", "nrrd_txt"]), **mutations)
def test_fuzz_nrrd(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    path = tmp_path / f"f{next(_names)}{suffix}"
    path.write_bytes(_mutate(blob, cut, flips))
    _check(read_nrrd, path)


@FUZZ
@given(kind=st.sampled_from(["mha", "mha_z"]), **mutations)
def test_fuzz_metaimage(tmp_path, seeds, kind, cut, flips):
    blob, suffix = seeds[kind]
    path = tmp_path / f"f{next(_names)}{suffix}"
    path.write_bytes(_mutate(blob, cut, flips))
    _check(read_metaimage, path)


@FUZZ
@given(header=st.binary(max_size=200), body=st.binary(max_size=300))
def test_fuzz_random_bytes_behind_each_magic(tmp_path, header, body):
    for magic, reader in ((b"DDS v3d\n", read_pvm), (b"PVM3\n", read_pvm),
                          (b"NRRD0004\n", read_nrrd), (b"NDims = 3\n", read_metaimage)):
        path = tmp_path / f"r{next(_names)}.bin"
        path.write_bytes(magic + header + b"\n\n" + body)
        _check(reader, path)
