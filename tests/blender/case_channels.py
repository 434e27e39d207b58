"""Multi-channel volumes in Blender: an ImageJ hyperstack, an OME-TIFF, a NRRD with a vector
axis and an MRC map import (the readers' wheels travel with the extension), a channel's ramp,
visibility and blend reach the frame, and a list that no longer matches is a clear report."""

import bpy
import numpy as np
import pytest
from bpy_harness import core_camera, render_view, view_matrices

SIZE = (32, 32)
RNG = np.random.default_rng(3)


def _fields() -> np.ndarray:
    """Three blobs, one per channel, (z, y, x, channel) uint16."""
    z, y, x = np.meshgrid(*(np.linspace(0, 1, n) for n in (12, 14, 16)), indexing="ij")
    blobs = [np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / 0.03)
             for cx, cy, cz in ((0.3, 0.4, 0.5), (0.7, 0.5, 0.4), (0.5, 0.6, 0.6))]
    return (np.stack(blobs, axis=-1) * 60000).astype(np.uint16)


@pytest.fixture
def hyperstack(tmp_path):
    import tifffile  # the extension's wheel

    path = tmp_path / "cells.tif"
    luts = [np.zeros((3, 256), np.uint8) for _ in range(3)]
    for index, lut in enumerate(luts):
        lut[index] = np.arange(256)
    tifffile.imwrite(path, np.moveaxis(_fields(), -1, 1), imagej=True,
                     metadata={"axes": "ZCYX", "Labels": ["dapi", "gfp", "rfp"] * 12, "LUTs": luts})
    return path


def _render(volray, obj):
    return render_view(volray, obj, SIZE)


def test_a_hyperstack_imports_as_one_object_with_a_ramp_per_channel(volray, hyperstack):
    obj = volray.addon.api.import_volume(hyperstack)
    assert [o for o in bpy.data.objects if o.volray.is_volume] == [obj]
    items = obj.volray.channels
    assert [c.name for c in items] == ["dapi", "gfp", "rfp"]
    nodes = obj.volray.transfer_material.node_tree.nodes
    assert [n.label for n in nodes if n.bl_idname == "ShaderNodeValToRGB"][1:] == ["gfp", "rfp"]
    # each ramp in its channel's LUT colour
    top = [volray.addon.channels.channel_ramp(obj, i).color_ramp.elements[-1].color[:3] for i in range(3)]
    np.testing.assert_allclose(top, np.eye(3), atol=1e-6)
    volume = volray.addon.api.volume_of(obj)
    assert volume.channel_count == 3


def test_the_frame_renders_the_channels_styles(volray, hyperstack):
    obj = volray.addon.api.import_volume(hyperstack)
    volume = volray.addon.api.volume_of(obj)
    view, projection = view_matrices(volray)
    camera = core_camera(volray, obj, view, projection)
    obj.volray.shading = "none"
    obj.volray.samples_auto = False
    obj.volray.samples = 96
    image = _render(volray, obj)
    styles = volray.addon.channels.styles(obj, volume)
    settings = volray.addon.object_settings.settings_of(obj)
    expected = volray.addon.worker.call(
        lambda w: w.raycaster().render(volume, None, camera, SIZE, settings, channels=styles))
    np.testing.assert_allclose(image, expected, atol=1e-6)
    assert image[..., 3].max() > 0.05
    # hiding the green channel takes its light out; a mip blend brings it back differently
    obj.volray.channels[1].visible = False
    hidden = _render(volray, obj)
    assert hidden[..., 1].sum() < 0.5 * image[..., 1].sum()
    obj.volray.channels[1].visible = True
    obj.volray.channels[1].blend = "mip"
    assert not np.allclose(_render(volray, obj), image, atol=1e-3)


def test_a_cutter_cuts_the_channels_as_the_core_does(volray, hyperstack):
    obj = volray.addon.api.import_volume(hyperstack)
    volume = volray.addon.api.volume_of(obj)
    view, projection = view_matrices(volray)
    camera = core_camera(volray, obj, view, projection)
    obj.volray.shading = "none"
    uncut = _render(volray, obj)
    box = bpy.data.objects.new("octant", None)
    box.empty_display_type, box.empty_display_size = "CUBE", 0.5
    box.location = obj.location
    bpy.context.scene.collection.objects.link(box)
    volray.addon.api.add_cutter(obj, obj=box, invert=True, cap="tf")
    bpy.context.view_layer.update()
    image = _render(volray, obj)
    item = volray.addon.frame.volume_item(obj)
    assert item.cuts.cutaways
    expected = volray.addon.worker.call(lambda w: w.raycaster().render(
        volume, None, camera, SIZE, item.settings, channels=volray.addon.channels.styles(obj, volume), cuts=item.cuts))
    np.testing.assert_allclose(image, expected, atol=1e-6)
    assert np.abs(image - uncut).max() > 0.05


def test_a_channel_list_that_no_longer_matches_is_reported(volray, hyperstack):
    obj = volray.addon.api.import_volume(hyperstack)
    obj.volray.channels.remove(2)
    with pytest.raises(volray.core.SettingsError, match="3 channels, the object's channel list 2"):
        _render(volray, obj)
    for item in obj.volray.channels:
        item.visible = False
    volray.addon.presets.apply_first_look(obj)  # makes the list anew
    assert len(obj.volray.channels) == 3 and _render(volray, obj)[..., 3].max() > 0.05


def test_an_ome_tiff_and_a_nrrd_vector_axis_import_with_their_names(volray, tmp_path):
    import nrrd
    import tifffile

    tifffile.imwrite(tmp_path / "c.ome.tif", np.moveaxis(_fields(), -1, 0), ome=True,
                     metadata={"axes": "CZYX", "Channel": {"Name": ["nuclei", "membrane", "actin"]}})
    obj = volray.addon.api.import_volume(tmp_path / "c.ome.tif")
    assert [c.name for c in obj.volray.channels] == ["nuclei", "membrane", "actin"]
    nrrd.write(str(tmp_path / "v.nrrd"), np.ascontiguousarray(np.transpose(_fields(), (2, 1, 0, 3))),
               {"kinds": ["space", "space", "space", "RGB-color"]})
    obj = volray.addon.api.import_volume(tmp_path / "v.nrrd")
    assert [c.name for c in obj.volray.channels] == ["R", "G", "B"]
    assert _render(volray, obj)[..., 3].max() > 0.05


def test_an_mrc_map_imports_in_its_units_windowed_by_sigma(volray, tmp_path):
    import mrcfile

    density = RNG.normal(0.0, 1.0, (10, 11, 12)).astype(np.float32)
    density[3:7, 3:8, 4:9] += 6.0
    with mrcfile.new(tmp_path / "map.mrc") as mrc:
        mrc.set_data(density)
        mrc.voxel_size = 1.2
    obj = volray.addon.api.import_volume(tmp_path / "map.mrc")
    volume = volray.addon.api.volume_of(obj)
    assert volume.channel_count == 1 and len(obj.volray.channels) == 0
    np.testing.assert_array_equal(volume.data, density)
    mean, rms = float(density.mean(dtype=np.float64)), float(density.std(dtype=np.float64))
    assert tuple(obj.volray.window) == pytest.approx((mean, min(mean + 5 * rms, float(density.max()))), rel=1e-6)


def test_the_channels_panel_shows_the_active_channel(volray, hyperstack):
    from types import SimpleNamespace

    from bpy_harness import RecordingLayout

    obj = volray.addon.api.import_volume(hyperstack)
    panel = volray.addon.channels.ChannelsPanel
    context = SimpleNamespace(object=obj)
    assert panel.poll(context)
    for active, window_owner in ((0, obj.volray), (2, obj.volray.channels[2])):
        obj.volray.active_channel = active
        calls = []
        panel.draw(SimpleNamespace(layout=RecordingLayout(calls)), context)
        shown = [(args[0], args[1]) for name, args, _ in calls if name in ("prop", "template_color_ramp")]
        assert all(prop in data.bl_rna.properties for data, prop in shown), shown
        assert (window_owner, "window") in shown
        assert (volray.addon.channels.channel_ramp(obj, active), "color_ramp") in shown
        assert any(name == "template_list" for name, _, _ in calls)
    # a one-channel volume's panel offers only to add channels from files
    one = SimpleNamespace(object=volray.addon.api.add_builtin("tori"))
    assert panel.poll(one)
    calls = []
    panel.draw(SimpleNamespace(layout=RecordingLayout(calls)), one)
    assert [(name, args) for name, args, _ in calls] == [("operator", ("volray.add_channel",))]
