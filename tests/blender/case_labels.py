"""Label maps in Blender: a Slicer-style segmentation imports with its segments' names and
colours in the object's label list, renders as the core's label request, a label's visibility
and the mode reach the frame, and a label map of another grid is a clear report."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from bpy_harness import RecordingLayout, core_camera, render_view, view_matrices

SIZE = (32, 32)
SEGMENTS = ((1, "left", (1.0, 0.0, 0.0)), (2, "right", (0.0, 0.0, 1.0)))


def _write_seg_nrrd(path, labels, segments=SEGMENTS):
    """A raw NRRD of ``labels`` (z, y, x) with Slicer's Segment<N>_* fields of ``segments``."""
    nz, ny, nx = labels.shape
    fields = ["NRRD0004", "type: uint8", "dimension: 3", f"sizes: {nx} {ny} {nz}", "encoding: raw"]
    for index, (value, name, colour) in enumerate(segments):
        fields += [f"Segment{index}_Name:={name}", f"Segment{index}_LabelValue:={value}",
                   f"Segment{index}_Color:={' '.join(map(str, colour))}"]
    path.write_bytes(("\n".join(fields) + "\n\n").encode("ascii") + np.ascontiguousarray(labels).tobytes())


@pytest.fixture
def segmentation(tmp_path):
    labels = np.zeros((16, 16, 16), dtype=np.uint8)
    labels[3:13, 3:13, 3:8] = 1
    labels[3:13, 3:13, 8:13] = 2
    path = tmp_path / "tissues.seg.nrrd"
    _write_seg_nrrd(path, labels)
    return path


def _render(volray, obj):
    return render_view(volray, obj, SIZE)


def test_a_label_map_imports_with_its_table_and_renders_alone(volray, segmentation):
    obj = volray.addon.api.import_volume(segmentation)
    volray.addon.labels.attach(obj, str(segmentation), "alone")
    items = obj.volray.labels
    assert [(item.value, item.name) for item in items] == [(1, "left"), (2, "right")]
    np.testing.assert_allclose([tuple(item.color) for item in items], [(1, 0, 0), (0, 0, 1)])
    obj.volray.shading = "none"
    obj.volray.samples_auto = False
    obj.volray.samples = 96
    image = _render(volray, obj)
    assert image[..., 3].max() > 0.5
    # red and blue mixed, never a colour outside them
    assert np.abs(image[..., 1]).max() < 1e-5 and image[..., 0].max() > 0.1 and image[..., 2].max() > 0.1
    # the frame is the core's label request of the same table
    view, projection = view_matrices(volray)
    camera = core_camera(volray, obj, view, projection)
    labels = volray.addon.labels.label_volume(obj)
    table = volray.addon.labels.table(obj, labels)
    settings = volray.addon.object_settings.settings_of(obj)
    request = volray.core.request.make_label_request(labels, table, camera, settings)
    expected = volray.addon.worker.call(lambda w: w.raycaster().render_request(request, SIZE))
    np.testing.assert_allclose(image, expected, atol=1e-6)
    # hiding the blue label leaves red only
    items[1].visible = False
    hidden = _render(volray, obj)
    assert np.abs(hidden[..., 2]).max() < 1e-5 and hidden[..., 0].max() > 0.1


def test_a_label_map_masks_and_tints_its_volume(volray, segmentation):
    obj = volray.addon.api.import_volume(segmentation)  # its own values stand for an intensity
    volray.addon.labels.attach(obj, str(segmentation), "tint")
    obj.volray.shading = "none"
    tinted = _render(volray, obj)
    assert tinted[..., 3].max() > 0.05 and np.abs(tinted[..., 1]).max() < 1e-5
    obj.volray.label_mode = "mask"
    obj.volray.labels[0].visible = False
    masked = _render(volray, obj)
    assert masked[..., 3].max() > 0.05 and not np.allclose(masked, tinted, atol=1e-3)


def test_a_label_map_of_another_grid_is_reported_and_changes_nothing(volray, segmentation, tmp_path):
    obj = volray.addon.api.add_builtin("sphere")
    with pytest.raises(volray.core.VolumeFormatError, match="shares its volume's grid"):
        volray.addon.labels.attach(obj, str(segmentation))
    assert obj.volray.label_source == "" and len(obj.volray.labels) == 0


def test_the_label_panel_lists_the_table(volray, segmentation):
    obj = volray.addon.api.import_volume(segmentation)
    volray.addon.labels.attach(obj, str(segmentation))
    calls = []
    layout = RecordingLayout(calls)
    context = SimpleNamespace(object=obj)
    panel = volray.addon.labels.LabelsPanel
    assert panel.poll(context)
    panel.draw(SimpleNamespace(layout=layout), context)
    shown = [args[1] for name, args, _options in calls if name == "prop"]
    assert {"label_source", "label_mode", "value"} <= set(shown)
    for name, args, _options in calls:
        if name == "prop":
            assert args[1] in args[0].bl_rna.properties, args
    lists = [args for name, args, _options in calls if name == "template_list"]
    assert lists and lists[0][0] == "VOLRAY_UL_labels" and lists[0][3] == "labels"
    # each row: visible, colour, name, opacity
    row_calls = []
    volray.addon.labels.LabelList.draw_item(None, None, RecordingLayout(row_calls), None, obj.volray.labels[0],
                                            0, None, None)
    assert [args[1] for name, args, _options in row_calls if name == "prop"] == ["visible", "color", "name", "opacity"]


# the MNI ICBM152 template and its tissue maps (../shared/volumes, see its README)
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "volumes"
MNI = {name: SHARED / f"mni_icbm152_{name}_tal_nlin_sym_09a_converted.nii.gz" for name in ("t1", "gm", "wm")}


def test_the_mni_template_renders_with_its_tissue_segmentation(volray, tmp_path):
    """The real MRI with a label map made from its grey- and white-matter maps (label 1 where
    grey matter dominates above one half, 2 for white matter): the T1 object tinted by its
    labels renders as the core's label request, showing both tissues' colours."""
    if not all(path.exists() for path in MNI.values()):
        pytest.skip("the MNI template is not in ../shared/volumes")
    core = volray.core
    gm, wm = (np.asarray(core.open_volume(MNI[name]).data, dtype=np.float32) for name in ("gm", "wm"))
    half = 0.5 * 255
    labels = np.where((gm > wm) & (gm > half), 1, np.where((wm > gm) & (wm > half), 2, 0)).astype(np.uint8)
    tissues = ((1, "grey matter", (0.95, 0.55, 0.35)), (2, "white matter", (0.35, 0.65, 1.0)))
    _write_seg_nrrd(tmp_path / "tissues.seg.nrrd", labels, tissues)
    obj = volray.addon.api.import_volume(MNI["t1"])
    volray.addon.labels.attach(obj, str(tmp_path / "tissues.seg.nrrd"), "tint")
    assert [item.name for item in obj.volray.labels] == ["grey matter", "white matter"]
    obj.volray.shading = "none"
    obj.volray.samples_auto = False
    obj.volray.samples = 128
    image = _render(volray, obj)
    view, projection = view_matrices(volray)
    camera = core_camera(volray, obj, view, projection)
    label_volume = volray.addon.labels.label_volume(obj)
    table = volray.addon.labels.table(obj, label_volume)
    api = volray.addon.api
    intensity = volray.addon.cache.load(*volray.addon.cache.key_of(obj))
    request = volray.core.request.make_label_request(label_volume, table, camera, api.render_settings(obj), mode="tint",
                                                     intensity=intensity, tf=api.transfer_function(obj),
                                                     window=api.window(obj))
    expected = volray.addon.worker.call(lambda w: w.raycaster().render_request(request, SIZE))
    np.testing.assert_allclose(image, expected, atol=1e-6)
    assert image[..., 3].max() > 0.3
    # both tissues show: somewhere more red than blue (grey matter), somewhere the opposite
    rgb = image[..., :3][image[..., 3] > 0.1]
    assert (rgb[:, 0] > rgb[:, 2]).any() and (rgb[:, 2] > rgb[:, 0]).any()
