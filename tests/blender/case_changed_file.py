"""A data file that changes on disk after it was loaded: a MetaImage volume's .raw truncated, or
rewritten with other values. Its memory map must not be read past the new end (a SIGBUS would
end this whole process, which tests/test_addon.py runs as a child of its own, so a crash shows
as a failure there): the next use reports the file, or reads the new values."""

import os

import bpy
import numpy as np
import pytest
from bpy_harness import read_image

DIMS = (24, 20, 16)  # W, H, D
SIZE = (40, 30)


def _blob(centre):
    w, h, d = DIMS
    z, y, x = np.meshgrid(np.linspace(0, 1, d), np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    blob = np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2) / 0.03)
    return np.clip(255 * blob, 0, 255).astype(np.uint8)


def _metaimage(folder, data):
    """blob.mhd naming blob.raw beside it; returns (header, data file)."""
    header, raw = folder / "blob.mhd", folder / "blob.raw"
    data.tofile(raw)
    header.write_text("ObjectType = Image\nNDims = 3\nDimSize = {} {} {}\nElementType = MET_UCHAR\n"
                      "ElementDataFile = blob.raw\n".format(*DIMS))
    return header, raw


def _scene(volray, tmp_path, data):
    scene = bpy.context.scene
    scene.render.engine = "VOLRAY"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    header, raw = _metaimage(tmp_path, data)
    obj = volray.addon.api.import_volume(header)
    obj.location = bpy.data.objects["Cube"].location  # in the start-up camera's view
    bpy.data.objects.remove(bpy.data.objects["Cube"])
    return obj, raw


def _render(tmp_path, name):
    bpy.context.scene.render.filepath = str(tmp_path / name)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_image(tmp_path / name)


def _rewrite(raw, data, how):
    if how == "in place":  # the same file (inode), the same size: only its time and bytes change
        with open(raw, "r+b") as fh:
            fh.write(data.tobytes())
    else:  # a new file renamed over the old one, as many tools save
        data.tofile(raw.with_suffix(".new"))
        os.replace(raw.with_suffix(".new"), raw)


def test_a_truncated_data_file_is_reported_and_a_rewritten_one_read_again(volray, tmp_path):
    api = volray.addon.api
    obj, raw = _scene(volray, tmp_path, _blob((0.3, 0.4, 0.5)))
    first = _render(tmp_path, "first.exr")
    assert first[..., 3].max() > 0.1
    os.truncate(raw, raw.stat().st_size // 2)
    with pytest.raises(volray.core.VolRayError, match="blob.raw: truncated"):
        # the panel's histogram reads every value: past the end of the old map, a SIGBUS
        volray.addon.histogram.line(api.volume_of(obj), tuple(obj.volray.window))
    with pytest.raises(RuntimeError, match="blob.raw: truncated"):
        bpy.ops.render.render(write_still=True)
    assert "blob.raw: truncated" in api.problem(obj)
    new = _blob((0.7, 0.6, 0.4))
    _rewrite(raw, new, "in place")
    assert api.problem(obj) is None
    np.testing.assert_array_equal(api.volume_of(obj).data, new)
    again = _render(tmp_path, "again.exr")
    assert np.abs(again - first).max() > 0.1  # the blob moved
    api.reload(obj)  # what reading the file afresh shows
    np.testing.assert_array_equal(_render(tmp_path, "reloaded.exr"), again)


@pytest.mark.parametrize("how", ["in place", "replaced"])
def test_a_data_file_rewritten_with_other_values_shows_them(volray, tmp_path, how):
    api = volray.addon.api
    obj, raw = _scene(volray, tmp_path, _blob((0.3, 0.4, 0.5)))
    first = _render(tmp_path, "first.exr")
    new = _blob((0.7, 0.6, 0.4))
    _rewrite(raw, new, how)
    np.testing.assert_array_equal(api.volume_of(obj).data, new)
    again = _render(tmp_path, "again.exr")
    assert np.abs(again - first).max() > 0.1
    api.reload(obj)
    np.testing.assert_array_equal(_render(tmp_path, "reloaded.exr"), again)
