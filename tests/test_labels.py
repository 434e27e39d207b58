"""Label maps (core/labels.py): the table, the three modes against the float64 reference, the
ray caster, skipping of hidden labels, Slicer segment names and the CLI's options and refusals."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scenes import perspective_oblique, rmse, settings

from core import Camera, SettingsError, Volume
from core.cli import main
from core.errors import VolumeFormatError
from core.io import open_volume
from core.labels import Label, LabelTable, label_scene, load_label_colors, table_of
from core.reference import render_reference
from core.request import make_label_request, make_request
from core.transfer import ControlPoint, TransferFunction

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from make_mni_labels import MAPS, tissue_labels, write_seg_nrrd  # noqa: E402

SIZE = (24, 24)
SAMPLES = 96
RED, GREEN, BLUE = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def slab_labels() -> Volume:
    """Label 1 below z = 12 and label 3 above it in x < 12; label 2 (a value between them)
    elsewhere, x >= 16: interpolating the values would make label 2 at the 1 | 3 boundary."""
    data = np.zeros((24, 24, 24), dtype=np.uint8)
    data[4:12, 4:20, 2:12] = 1
    data[12:20, 4:20, 2:12] = 3
    data[4:20, 4:20, 16:22] = 2
    return Volume(data, name="slabs")


def rgb_table(opacity: float = 0.5) -> LabelTable:
    return LabelTable((Label(1, RED, opacity, name="red"), Label(2, GREEN, opacity, name="green"),
                       Label(3, BLUE, opacity, name="blue")))


def along_boundary() -> Camera:
    """Looks along +y, the 1 | 3 boundary plane z = 0.5 edge-on; image columns run along +x."""
    return Camera.orthographic((0.5, -3.0, 0.5), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), 1.2)


def intensity() -> Volume:
    """A smooth ramp along x, on the label map's grid."""
    ramp = np.linspace(0.0, 1.0, 24, dtype=np.float32)
    return Volume(np.broadcast_to(ramp, (24, 24, 24)).copy(), window=(0.0, 1.0), name="ramp")


def grey_tf() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (1, 1, 1), 0.4)], name="grey")


def columns_between(lo: float, hi: float, width: int) -> np.ndarray:
    """The image columns of along_boundary() whose rays run at box lo < x < hi."""
    centres = 0.5 + ((np.arange(width) + 0.5) / width - 0.5) * 1.2
    return np.flatnonzero((centres > lo) & (centres < hi))


# -- the table ---------------------------------------------------------------------------------
def test_a_table_refuses_bad_labels():
    with pytest.raises(SettingsError, match="listed twice"):
        LabelTable((Label(1, RED), Label(1, BLUE))).checked()
    with pytest.raises(SettingsError, match="colour"):
        LabelTable((Label(1, (2, 0, 0)),)).checked()
    with pytest.raises(SettingsError, match="opacity"):
        LabelTable((Label(1, RED, 1.5),)).checked()
    with pytest.raises(SettingsError, match="background"):
        LabelTable((Label(0, RED),)).checked()


def test_label_colours_load_from_json_and_refuse_bad_files(tmp_path):
    good = tmp_path / "colours.json"
    good.write_text(json.dumps({"1": [1, 0, 0, 0.5], "7": [0, 0, 1, 1]}))
    table = load_label_colors(good)
    assert [(label.value, label.color, label.opacity) for label in table.labels] == [
        (1, RED, 0.5), (7, BLUE, 1.0)]
    for text, message in (('{"a": [1, 0, 0, 1]}', "not a label value"), ('{"1": [1, 0, 0]}', r"\[r, g, b, a\]"),
                          ("[1, 2]", "one entry per label"), ('{"1": [1, 0, 0, 3]}', "opacity")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(SettingsError, match=message) as raised:
            load_label_colors(bad)
        assert str(bad) in str(raised.value)


def test_a_volume_without_names_gets_one_label_per_value():
    table = table_of(slab_labels())
    assert [label.value for label in table.labels] == [1, 2, 3]
    assert len({label.color for label in table.labels}) == 3


def test_a_label_map_holds_whole_numbers_on_the_intensity_grid():
    with pytest.raises(VolumeFormatError, match="whole numbers"):
        label_scene(Volume(np.full((4, 4, 4), 0.5, np.float32)), rgb_table())
    with pytest.raises(VolumeFormatError, match="share one grid"):
        label_scene(slab_labels(), rgb_table(), "tint", Volume(np.zeros((4, 4, 4), np.uint8)), grey_tf())
    with pytest.raises(SettingsError, match="needs an intensity"):
        label_scene(slab_labels(), rgb_table(), "mask")


def test_a_slicer_segmentation_brings_its_names_colours_and_values(tmp_path):
    data = np.zeros((6, 6, 6), dtype=np.uint8)
    data[1:3] = 1
    data[3:5] = 2
    path = tmp_path / "tissues.seg.nrrd"
    write_seg_nrrd(path, data, (1.0, 1.0, 1.0))
    table = table_of(open_volume(path))
    assert [(label.value, label.name) for label in table.labels] == [(1, "grey matter"), (2, "white matter")]
    assert table.labels[0].color == (0.95, 0.55, 0.35)


# -- the model and the ray caster ----------------------------------------------------------------
def label_image(gl, request, size=SIZE):
    return gl.render_request(request, size)


def test_labels_never_show_a_colour_outside_the_tables_mixtures(gl):
    """Viewed edge-on along the boundary of labels 1 (red) and 3 (blue), the rays there cross
    both: their colour mixes red and blue, never label 2's green (which interpolating the label
    values would give), on the GPU and in the reference."""
    camera = along_boundary()
    request = make_label_request(slab_labels(), rgb_table(), camera, settings(samples=SAMPLES))
    image = label_image(gl, request)
    reference = render_reference(request.volume, None, camera, SIZE, channels=request.channels)
    left = columns_between(3 / 24, 11 / 24, SIZE[0])
    rows = slice(SIZE[1] // 2 - 2, SIZE[1] // 2 + 2)  # the rays along z = 0.5, the boundary
    for picture in (image, reference):
        region = picture[rows, left]
        assert region[..., 3].min() > 0.3
        assert np.abs(region[..., 1]).max() < 1e-5, region[..., 1].max()
        assert region[..., 0].max() > 0.1 and region[..., 2].max() > 0.1
    # the green label shows where it is: the table's colours reach the image
    assert image[..., 1].max() > 0.3
    # the counter-model: the label values rendered as a scalar through a colour ramp 1 red,
    # 2 green, 3 blue puts green on the boundary
    values = Volume(slab_labels().data, window=(0.0, 3.0))
    ramp = TransferFunction([ControlPoint(0.0, (0, 0, 0), 0.0), ControlPoint(1 / 3, RED, 0.5),
                             ControlPoint(2 / 3, GREEN, 0.5), ControlPoint(1.0, BLUE, 0.5)])
    naive = gl.render(values, ramp, camera, SIZE, settings(samples=SAMPLES))
    assert naive[rows, left, 1].max() > 0.05


def test_a_label_map_matches_the_reference(gl):
    camera = perspective_oblique()
    request = make_label_request(slab_labels(), rgb_table(0.7), camera, settings(samples=SAMPLES))
    assert request.labels is not None and [label.name for label in request.labels.labels] == ["red", "green", "blue"]
    image = label_image(gl, request)
    reference = render_reference(request.volume, None, camera, SIZE, channels=request.channels)
    assert image[..., 3].max() > 0.5
    assert rmse(image, reference) < 0.01, rmse(image, reference)


def test_boundaries_are_smooth_not_voxel_blocks():
    """A label's indicator is sampled trilinearly: between a voxel inside and one outside the
    label's extinction falls continuously (the reference's field at the boundary)."""
    volume, _, styles = label_scene(slab_labels(), rgb_table())
    from core.reference import TrilinearField

    red = TrilinearField(volume.channel_volume(0).with_windows([styles[0].window]))
    # across the label's bottom face at z index 4 (voxel centres at (k + 0.5) / 24)
    z = np.linspace(3.5, 4.5, 11) / 24
    points = np.stack([np.full_like(z, 7.5 / 24), np.full_like(z, 10.5 / 24), z], axis=-1)
    s = red(points)
    assert s[0] == pytest.approx(0.0) and s[-1] == pytest.approx(1.0)
    assert np.all(np.diff(s) > 0.0)


def test_a_hidden_label_leaves_the_image_without_it_and_its_bricks_are_skipped(gl):
    from core.bench.instrumentation import FETCHES, JUMPS, work_counts

    data = np.zeros((64, 64, 64), dtype=np.uint8)
    data[4:12, 4:12, 4:12] = 1
    data[16:60, 16:60, 16:60] = 2
    labels = Volume(data)
    table = LabelTable((Label(1, RED, 0.8), Label(2, BLUE, 0.8, visible=False)))
    camera = perspective_oblique()
    request = make_label_request(labels, table, camera, settings(samples=SAMPLES, empty_skipping=True))
    without = make_label_request(Volume(np.where(data == 1, 1, 0).astype(np.uint8)), LabelTable(table.labels[:1]),
                                 camera, settings(samples=SAMPLES, empty_skipping=True))
    np.testing.assert_allclose(label_image(gl, request), label_image(gl, without), atol=1e-6)
    marched = make_label_request(labels, table, camera, settings(samples=SAMPLES, empty_skipping=False))
    skipped_counts, marched_counts = (work_counts(gl, r, SIZE) for r in (request, marched))
    assert skipped_counts[..., JUMPS].sum() > 0
    assert skipped_counts[..., FETCHES].sum() < 0.3 * marched_counts[..., FETCHES].sum()


def test_mask_shows_the_intensity_only_inside_the_labels(gl):
    camera = along_boundary()
    table = rgb_table().replace_label(2, visible=False)
    request = make_label_request(slab_labels(), table, camera, settings(samples=SAMPLES), mode="mask",
                                 intensity=intensity(), tf=grey_tf())
    assert request.volume.channel_count == 1 and request.label_mode == "mask"
    image = label_image(gl, request)
    plain = gl.render(intensity(), grey_tf(), camera, SIZE, settings(samples=SAMPLES))
    right = columns_between(0.6, 0.95, SIZE[0])
    # the hidden label 2's columns and the label-free border show nothing; labels 1 and 3 show
    assert image[:, right, 3].max() < 1e-6 and plain[3:-3, right, 3].min() > 0.1
    assert image[SIZE[1] // 2, columns_between(-1.0, 0.45, SIZE[0])[-1], 3] > 0.05
    reference = render_reference(request.volume, request.tf, camera, SIZE)
    assert rmse(image, reference) < 0.01
    # a mask of every voxel is the intensity itself
    everything = Volume(np.ones((24, 24, 24), np.uint8))
    whole = make_label_request(everything, LabelTable((Label(1, RED),)), camera, settings(samples=SAMPLES),
                               mode="mask", intensity=intensity(), tf=grey_tf())
    np.testing.assert_allclose(label_image(gl, whole), plain, atol=1e-6)


def halves() -> Volume:
    """Label 1 below z = 12, label 3 above: every ray of along_boundary() in one label or two."""
    data = np.ones((24, 24, 24), dtype=np.uint8)
    data[12:] = 3
    return Volume(data, name="halves")


def test_tint_colours_the_intensity_by_its_label(gl):
    camera = along_boundary()
    request = make_label_request(halves(), rgb_table(1.0), camera, settings(samples=SAMPLES), mode="tint",
                                 intensity=intensity(), tf=grey_tf())
    # one channel per visible label and one for the voxels of none
    assert request.volume.channel_count == 4
    image = label_image(gl, request)
    reference = render_reference(request.volume, None, camera, SIZE, channels=request.channels)
    assert rmse(image, reference) < 0.01, rmse(image, reference)
    inside = columns_between(0.3, 0.95, SIZE[0])
    below, above = image[SIZE[1] - 6:SIZE[1] - 4, inside], image[4:6, inside]  # row 0 at the top
    # the grey ramp tinted red below the boundary and blue above it, nothing else
    assert below[..., 0].min() > 0.05 and np.abs(below[..., 1:3]).max() < 1e-5
    assert above[..., 2].min() > 0.05 and np.abs(above[..., 0:2]).max() < 1e-5
    # each label's share of the untinted intensity's alpha: the ramp's opacity, unchanged
    plain = gl.render(intensity(), grey_tf(), camera, SIZE, settings(samples=SAMPLES))
    np.testing.assert_allclose(below[..., 3], plain[SIZE[1] - 6:SIZE[1] - 4, inside, 3], atol=1e-4)


# -- the command line ----------------------------------------------------------------------------
@pytest.fixture
def label_files(tmp_path):
    path = tmp_path / "labels.seg.nrrd"
    write_seg_nrrd(path, slab_labels().data, (1.0, 1.0, 1.0))
    colours = tmp_path / "colours.json"
    colours.write_text(json.dumps({"1": [1, 0, 0, 0.6], "2": [0, 1, 0, 0.6]}))
    return path, colours


def test_the_cli_renders_a_label_map_alone_and_with_its_intensity(tmp_path, label_files, gl, capsys):
    path, colours = label_files
    out = tmp_path / "labels.npy"
    base = ["render", "--size", "16", "16", "--samples", "64", "--shading", "none", "--labels", str(path)]
    assert main([*base, "--label-colors", str(colours), "--out", str(out)]) == 0
    image = np.load(out)
    assert image[..., 3].max() > 0.3 and np.abs(image[..., 2]).max() < 1e-5  # label 3 has no colour: hidden
    assert main([*base, "--volume", "builtin:marschner-lobb", "--label-mode", "tint", "--out", str(out)]) == 2
    assert "share one grid" in capsys.readouterr().err


@pytest.mark.parametrize("problem, message", [
    ("colours", "--label-colors"), ("grid", "share one grid"), ("mode", "needs an intensity"),
    ("cuts", "does not apply with --labels")])
def test_the_cli_refuses_bad_tables_and_grids_naming_them(tmp_path, label_files, capsys, problem, message):
    path, colours = label_files
    args = ["render", "--size", "8", "8", "--labels", str(path), "--out", str(tmp_path / "x.npy")]
    if problem == "colours":
        colours.write_text('{"1": [1, 0]}')
        args += ["--label-colors", str(colours)]
        message = str(colours)
    elif problem == "grid":
        args += ["--volume", "builtin:marschner-lobb"]
    elif problem == "mode":
        args += ["--label-mode", "mask"]
    else:
        args += ["--crop", "0", "0", "0", "0.5", "0.5", "0.5"]
    assert main(args) == 2
    error = capsys.readouterr().err
    assert message in error, error
    assert not (tmp_path / "x.npy").exists()


@pytest.mark.skipif(not all(p.exists() for p in MAPS.values()), reason="the MNI maps (../shared/volumes) are absent")
def test_the_mni_template_renders_with_its_tissue_labels(tmp_path, gl):
    gm, wm = (open_volume(MAPS[name]) for name in ("gm", "wm"))
    labels = tissue_labels(gm.data, wm.data)
    assert set(np.unique(labels)) == {0, 1, 2}
    path = tmp_path / "tissues.seg.nrrd"
    write_seg_nrrd(path, labels, gm.spacing)
    out = tmp_path / "mni.npy"
    assert main(["render", "--volume", str(MAPS["t1"]), "--labels", str(path), "--label-mode", "tint",
                 "--size", "48", "48", "--samples", "128", "--out", str(out)]) == 0
    image = np.load(out)
    assert np.isfinite(image).all() and image[..., 3].max() > 0.5
    # both tissues' tints reach the image: grey matter warm (r > b), white matter cool (b > r)
    seen = image[image[..., 3] > 0.2]
    assert (seen[:, 0] > seen[:, 2]).any() and (seen[:, 2] > seen[:, 0]).any()


def test_a_label_request_is_a_channel_request():
    """The label table travels in the request; its volume and styles are plain channels."""
    request = make_label_request(slab_labels(), rgb_table(), perspective_oblique(), settings(samples=SAMPLES))
    again = make_request(request.volume, None, perspective_oblique(), settings(samples=SAMPLES),
                         channels=request.channels)
    assert again.channels == request.channels and again.labels is None


def test_editing_colours_reuses_the_voxels_and_hiding_a_label_remakes_them():
    labels = slab_labels()
    first, _, styles = label_scene(labels, rgb_table())
    recoloured, _, restyled = label_scene(labels, rgb_table().replace_label(1, color=GREEN, opacity=0.2))
    assert recoloured is first and restyled[0].tf != styles[0].tf
    fewer, _, _ = label_scene(labels, rgb_table().replace_label(2, visible=False))
    assert fewer is not first and fewer.channel_count == 2
