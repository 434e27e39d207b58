"""Modules the core imports only where present, which a Blender lacks and the extension does not
carry (tqdm for progress bars, zarr for OME-Zarr): without them the add-on still builds a
pyramid (no bar) and an OME-Zarr store is a clear report naming the store and the package."""

import importlib.util

import bpy
import numpy as np
import pytest


@pytest.mark.parametrize("module", ["tqdm", "zarr"])
def test_this_python_lacks_the_optional_module(module):
    assert importlib.util.find_spec(module) is None  # else this case tests nothing


def test_a_pyramid_builds_without_tqdm(volray):
    lod = importlib.import_module(f"{volray.core.__name__}.gpu.lod")
    data = np.random.default_rng(1).random((40, 36, 34)).astype(np.float32)
    pyramid = lod.build_pyramid(data, "noise", progress=True)
    assert len(pyramid.levels) > 1


def test_an_ome_zarr_store_without_zarr_is_a_clear_report(volray, tmp_path):
    store = tmp_path / "cells.ome.zarr"
    store.mkdir()
    (store / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group", "attributes": {"ome": {}}}')
    before = set(bpy.data.objects)
    with pytest.raises(volray.core.errors.VolumeFormatError, match="needs the zarr package") as caught:
        volray.addon.api.import_volume(str(store))
    assert str(store) in str(caught.value)
    assert set(bpy.data.objects) == before
