"""The core's optional modules inside a Blender that holds only what Blender ships: tqdm (progress
bars), which the extension does not carry, so a pyramid builds without a bar; zarr, which the
extension brings as wheels with its compiled codecs and fsspec's HTTP client, so an OME-Zarr
store opens and renders from a folder and over HTTP."""

import functools
import gzip
import http.server
import importlib.util
import json
import threading
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_harness import EXTENSION_SITE
from mathutils import Matrix

CHUNK = 16  # voxels per axis of a chunk; level 0's shards hold 2 x 2 x 2 of them
SHARD = 2 * CHUNK
NO_CHUNK = 2 ** 64 - 1  # a shard index's (offset, size) of a chunk the shard does not hold


def test_this_python_lacks_tqdm():
    assert importlib.util.find_spec("tqdm") is None  # else this case tests nothing


def test_a_pyramid_builds_without_tqdm(volray):
    lod = importlib.import_module(f"{volray.core.__name__}.gpu.lod")
    data = np.random.default_rng(1).random((40, 36, 34)).astype(np.float32)
    pyramid = lod.build_pyramid(data, "noise", progress=True)
    assert len(pyramid.levels) > 1


@pytest.mark.parametrize("module", ["zarr", "numcodecs", "crc32c", "donfig", "yaml", "fsspec", "aiohttp"])
def test_zarr_and_its_codecs_come_from_the_extensions_wheels(volray, module):
    imported = importlib.import_module(module)  # numcodecs and crc32c: compiled for this Python
    assert imported.__file__.startswith(str(EXTENSION_SITE)), imported.__file__


def _crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), bit by bit: the zarr crc32c codec's checksum, made without it."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def _write_sharded_level(folder, data: np.ndarray) -> None:
    """``data`` (z, y, x, uint16) as a Zarr v3 array written by hand: shards of 2 x 2 x 2 gzip
    chunks, each shard's index at its end with its CRC-32C, the edge chunks padded with 0."""
    folder.mkdir()
    inner = [{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "gzip", "configuration": {"level": 1}}]
    (folder / "zarr.json").write_text(json.dumps({
        "zarr_format": 3, "node_type": "array", "shape": list(data.shape), "data_type": "uint16",
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [SHARD] * 3}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}}, "fill_value": 0,
        "codecs": [{"name": "sharding_indexed", "configuration": {
            "chunk_shape": [CHUNK] * 3, "codecs": inner, "index_location": "end",
            "index_codecs": [{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "crc32c"}]}}],
        "dimension_names": ["z", "y", "x"], "attributes": {}}))
    for shard in np.ndindex(*(-(-n // SHARD) for n in data.shape)):
        body, index = b"", []
        for chunk in np.ndindex(2, 2, 2):
            start = [s * SHARD + c * CHUNK for s, c in zip(shard, chunk, strict=True)]
            if any(b >= n for b, n in zip(start, data.shape, strict=True)):
                index.append((NO_CHUNK, NO_CHUNK))
                continue
            block = np.zeros((CHUNK,) * 3, np.uint16)
            part = data[tuple(slice(b, b + CHUNK) for b in start)]
            block[tuple(slice(0, n) for n in part.shape)] = part
            packed = gzip.compress(block.astype("<u2").tobytes(), compresslevel=1)
            index.append((len(body), len(packed)))
            body += packed
        table = np.array(index, "<u8").tobytes()
        key = folder / "c" / "/".join(map(str, shard))
        key.parent.mkdir(parents=True, exist_ok=True)
        key.write_bytes(body + table + _crc32c(table).to_bytes(4, "little"))


def _write_store(store, level0: np.ndarray, level1: np.ndarray) -> None:
    """An NGFF 0.5 multiscale: level 0 written by hand (sharded), level 1 by the extension's
    zarr (its default codec, zstd, compiled in numcodecs)."""
    import zarr

    store.mkdir()
    # z, y, x: z spaced 2; level 1's first voxel centred on level 0's first two
    datasets = [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [2.0, 1.0, 1.0]}]},
                {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [4.0, 2.0, 2.0]},
                                                            {"type": "translation", "translation": [1.0, 0.5, 0.5]}]}]
    (store / "zarr.json").write_text(json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {"ome": {
        "version": "0.5", "multiscales": [{"axes": [{"name": a, "type": "space"} for a in "zyx"],
                                           "datasets": datasets}]}}}))
    _write_sharded_level(store / "0", level0)
    coarse = zarr.create_array(str(store / "1"), shape=level1.shape, dtype=level1.dtype, chunks=(CHUNK,) * 3,
                               zarr_format=3)
    coarse[...] = level1


def test_an_ome_zarr_store_opens_and_renders(volray, tmp_path):
    z, y, x = np.mgrid[:40, :36, :34]
    level0 = (60000 * np.exp(-((z - 20) ** 2 + (y - 18) ** 2 + (x - 17) ** 2) / 120.0)).astype(np.uint16)
    level1 = level0[::2, ::2, ::2].copy()
    store = tmp_path / "cells.ome.zarr"
    _write_store(store, level0, level1)
    api = volray.addon.api
    before = set(bpy.data.objects)
    obj = api.import_volume(str(store))
    assert set(bpy.data.objects) - before == {obj}
    assert obj.name == "cells"  # less the store's two-part suffix
    volume = api.volume_of(obj)
    pyramid = volray.core.bricks.pyramid_of(volume)
    assert pyramid is not None and pyramid.dims == (34, 36, 40) and len(pyramid.levels) == 2
    assert pyramid.levels[1].factor == (2.0, 2.0, 2.0) and pyramid.levels[1].offset == (0.0, 0.0, 0.0)
    np.testing.assert_array_equal(pyramid.levels[0].data[:, :, :], level0)  # gzip chunks, CRC-32C index
    np.testing.assert_array_equal(pyramid.levels[1].data[:, :, :], level1)  # zstd
    np.testing.assert_allclose(volume.extent, np.array([34, 36, 80]) / 80)  # x, y, z; z spaced 2
    camera = volray.core.default_camera(volume.extent)
    image = api.render(obj, Matrix(camera.view.tolist()), Matrix(camera.projection(1.0).tolist()), (32, 32))
    assert image.shape == (32, 32, 4) and np.isfinite(image).all()
    assert image[..., 3].max() > 0.05 and int((image[..., 3] > 0.01).sum()) > 20


def test_a_broken_shard_is_a_clear_report(volray, tmp_path):
    """The level's voxels are read on import (the store is small: its overview), so a shard
    whose index fails its checksum is refused there, naming the store, the scene unchanged."""
    level0 = np.full((40, 36, 34), 1000, np.uint16)
    store = tmp_path / "broken.ome.zarr"
    _write_store(store, level0, level0[::2, ::2, ::2].copy())
    shard = store / "0" / "c" / "0" / "0" / "0"
    damaged = bytearray(shard.read_bytes())
    damaged[-1] ^= 0xFF  # the index's CRC-32C no longer matches it
    shard.write_bytes(bytes(damaged))
    before = set(bpy.data.objects)
    with pytest.raises(volray.core.errors.VolumeFormatError, match="checksum") as caught:
        volray.addon.api.import_volume(str(store))
    assert str(store) in str(caught.value)
    assert set(bpy.data.objects) == before


class _RangeHandler(http.server.SimpleHTTPRequestHandler):
    """The standard library's file server, quiet, answering byte ranges ("bytes=a-b", "bytes=-n"),
    as web servers do: zarr reads a shard's index as the last bytes of the shard."""

    def log_message(self, *args) -> None:
        pass

    def do_GET(self) -> None:
        asked = self.headers.get("Range", "")
        path = Path(self.translate_path(self.path))
        if not asked.startswith("bytes=") or not path.is_file():
            return super().do_GET()
        body = path.read_bytes()
        first, _, last = asked.removeprefix("bytes=").partition("-")
        start = len(body) - int(last) if not first else int(first)
        end = len(body) if not first or not last else int(last) + 1
        part = body[max(start, 0):end]
        self.send_response(206)
        self.send_header("Content-Range", f"bytes {max(start, 0)}-{max(start, 0) + len(part) - 1}/{len(body)}")
        self.send_header("Content-Length", str(len(part)))
        self.end_headers()
        self.wfile.write(part)


@pytest.fixture
def http_folder(tmp_path):
    """(tmp_path, the URL of a local HTTP server serving it)."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             functools.partial(_RangeHandler, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield tmp_path, f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_an_ome_zarr_store_opens_over_http(volray, http_folder):
    """fsspec and aiohttp from the wheels read the store: the add-on imports its URL (kept as
    it is, never made a path) and renders it."""
    folder, url = http_folder
    level0 = np.random.default_rng(2).integers(0, 60000, (40, 36, 34), dtype=np.uint16)
    _write_store(folder / "cells.ome.zarr", level0, level0[::2, ::2, ::2].copy())
    core, api = volray.core, volray.addon.api
    obj = api.import_volume(f"{url}/cells.ome.zarr/")
    assert obj.name == "cells" and volray.addon.packing.source_of(obj.volray) == f"{url}/cells.ome.zarr/"
    volume = api.volume_of(obj)
    pyramid = core.bricks.pyramid_of(volume)
    assert pyramid is not None and pyramid.dims == (34, 36, 40)
    np.testing.assert_array_equal(pyramid.levels[0].data[:, :, :], level0)
    camera = core.default_camera(volume.extent)
    image = api.render(obj, Matrix(camera.view.tolist()), Matrix(camera.projection(1.0).tolist()), (32, 32))
    assert np.isfinite(image).all() and image[..., 3].max() > 0.05
    before = set(bpy.data.objects)
    with pytest.raises(core.errors.VolumeFormatError, match="nothing.zarr"):
        api.import_volume(f"{url}/nothing.zarr")
    assert set(bpy.data.objects) == before
