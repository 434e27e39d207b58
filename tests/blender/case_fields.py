"""Several files on one grid as the channels of one volume object (Add Channel from File): the
three fields render as the CLI renders ``--volume A --add-channel B --add-channel C`` with a
``--tf`` each, a file of another grid is a clear report that changes nothing, and the added
files are kept as the object's own are: saved and reopened, seen by packers, in final frames."""

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_harness import EXTENSION_SITE, core_camera, engine_id, read_image, render_view, view_matrices
from mathutils import Matrix

SIZE = (32, 32)
ROOT = Path(__file__).resolve().parents[2]
TFS = [ROOT / "docs" / "tf" / f"mni-{name}.json" for name in ("t1", "gm", "wm")]
# the MNI ICBM152 template and its tissue maps (../shared/volumes, see its README)
SHARED = ROOT.parent / "shared" / "volumes"
MNI = [SHARED / f"mni_icbm152_{name}_tal_nlin_sym_09a_converted.nii.gz" for name in ("t1", "gm", "wm")]
SPACING = 1.5


def _write_fields(folder, names=("t1", "gm", "wm"), affine=None):
    """Three NIfTI files of one grid (nibabel: the extension's wheel): a head-like ball (uint8,
    0..255) and two tissue shells (float32, 0..1), as the MNI template and its maps hold."""
    import nibabel as nib

    folder.mkdir(exist_ok=True)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (20, 22, 24)), indexing="ij")
    radius = np.sqrt(x**2 + y**2 + z**2)
    fields = [np.clip(255 * (1.2 - radius), 0, 255).astype(np.uint8),
              np.exp(-((radius - 0.75) / 0.12) ** 2).astype(np.float32),
              np.exp(-((radius - 0.4) / 0.15) ** 2).astype(np.float32)]
    affine = np.diag([SPACING, SPACING, SPACING, 1.0]) if affine is None else affine
    paths = []
    for name, data in zip(names, fields, strict=True):
        path = folder / f"{name}.nii.gz"
        nib.save(nib.Nifti1Image(np.ascontiguousarray(data.transpose(2, 1, 0)), affine), path)
        paths.append(path)
    return paths


@pytest.fixture
def fields(tmp_path):
    return _write_fields(tmp_path / "fields")


def _three_fields(volray, paths):
    """The first file imported, the others added as channels, each channel's ramp from the
    README's transfer functions (docs/tf/mni-*.json) and windowed as the README's command
    windows them (--channel-window 2 0 1, 3 0 1; the first its own, as --tf leaves it)."""
    api = volray.addon.api
    obj = api.import_volume(paths[0])
    assert api.add_channel(obj, paths[1]) == [paths[1].name]
    assert api.add_channel(obj, paths[2]) == [paths[2].name]
    tfs = [volray.core.TransferFunction.load(path) for path in TFS]
    api.set_transfer_function(obj, tfs[0])
    for index in (1, 2):
        volray.addon.ramp.set_from_transfer_function(volray.addon.channels.channel_ramp(obj, index).color_ramp,
                                                     tfs[index])
        obj.volray.channels[index].window = (0.0, 1.0)
    obj.volray.window = volray.core.open_volume(paths[0]).window
    obj.volray.shading = "none"
    obj.volray.samples_auto = False
    obj.volray.samples = 128
    return obj


def _cli_render(volray, paths, camera, tmp_path):
    """The CLI's frame of the three files (a python -m core process, the extension's wheels on
    its path) through ``camera``, with the README's --tf and --channel-window options."""
    (tmp_path / "camera.json").write_text(json.dumps(camera.to_dict()))
    package = Path(volray.core.__file__).resolve().parents[1]
    command = [sys.executable, "-m", "core", "render", "--volume", str(paths[0]),
               "--add-channel", str(paths[1]), "--add-channel", str(paths[2]),
               *(arg for tf in TFS for arg in ("--tf", str(tf))),
               "--channel-window", "2", "0", "1", "--channel-window", "3", "0", "1",
               "--camera", str(tmp_path / "camera.json"), "--shading", "none", "--samples", "128",
               "--size", str(SIZE[0]), str(SIZE[1]), "--out", str(tmp_path / "cli.npy")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(package), str(EXTENSION_SITE)))}
    result = subprocess.run(command, cwd=package, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return np.load(tmp_path / "cli.npy")


@pytest.mark.parametrize("data", ["synthetic", "mni"])
def test_three_files_render_as_the_clis_three_field_volume(volray, tmp_path, data):
    if data == "mni":
        if not all(path.exists() for path in MNI):
            pytest.skip("the MNI template is not in ../shared/volumes")
        paths = MNI
    else:
        paths = _write_fields(tmp_path / "fields")
    obj = _three_fields(volray, paths)
    assert [item.name for item in obj.volray.channels] == [path.name for path in paths]
    assert volray.addon.api.volume_of(obj).channel_count == 3
    image = render_view(volray, obj, SIZE)
    view, projection = view_matrices(volray)
    expected = _cli_render(volray, paths, core_camera(volray, obj, view, projection), tmp_path)
    assert expected[..., 3].max() > 0.2
    np.testing.assert_allclose(image, expected, atol=2e-5)
    # each field shows: hiding the white matter (blue) takes blue light out
    obj.volray.channels[2].visible = False
    assert render_view(volray, obj, SIZE)[..., 2].sum() < 0.9 * image[..., 2].sum()


def test_an_added_channel_gets_its_own_ramp_and_first_look(volray, fields):
    api = volray.addon.api
    obj = api.import_volume(fields[0])
    ramp_before = api.transfer_function(obj)
    window_before = tuple(obj.volray.window)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.volray.add_channel("EXEC_DEFAULT", filepath=str(fields[1])) == {"FINISHED"}
    items = obj.volray.channels
    assert [item.name for item in items] == ["t1.nii.gz", "gm.nii.gz"]
    # the object's own channel is as it was; the new one has the first look of its data
    assert api.transfer_function(obj) == ramp_before and tuple(obj.volray.window) == window_before
    look = volray.core.channels.first_look_styles(api.volume_of(obj))[1]
    assert tuple(items[1].window) == pytest.approx(look.window, rel=1e-6)
    node = volray.addon.channels.channel_ramp(obj, 1)
    assert node is not None and node.label == "gm.nii.gz"
    assert render_view(volray, obj, SIZE)[..., 3].max() > 0.05


def test_a_file_of_another_grid_is_refused_and_changes_nothing(volray, fields, tmp_path):
    api = volray.addon.api
    obj = api.import_volume(fields[0])
    before = render_view(volray, obj, SIZE)
    images = set(bpy.data.images.keys())
    moved = np.diag([SPACING, SPACING, SPACING, 1.0])
    moved[:3, 3] = (20.0, 0.0, 0.0)
    elsewhere = _write_fields(tmp_path / "moved", affine=moved)[1]
    coarser = _write_fields(tmp_path / "coarse", affine=np.diag([SPACING, SPACING, 2 * SPACING, 1.0]))[1]
    for path, problem in ((elsewhere, "places its grid elsewhere"), (coarser, "has spacing 1.5 1.5 3")):
        with pytest.raises(volray.core.VolumeFormatError, match=problem) as error:
            api.add_channel(obj, path)
        assert str(path) in str(error.value)
        bpy.context.view_layer.objects.active = obj
        with pytest.raises(RuntimeError, match=problem):  # the operator's error report
            bpy.ops.volray.add_channel("EXEC_DEFAULT", filepath=str(path))
    with pytest.raises(volray.core.VolRayError, match="missing.nii.gz"):
        api.add_channel(obj, tmp_path / "missing.nii.gz")
    assert len(obj.volray.added_channels) == 0 and len(obj.volray.channels) == 0
    assert set(bpy.data.images.keys()) == images
    np.testing.assert_allclose(render_view(volray, obj, SIZE), before, atol=0)


def test_the_added_files_are_saved_reopened_and_seen_by_packers(volray, fields, tmp_path):
    obj = _three_fields(volray, fields)
    before = render_view(volray, obj, SIZE)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    # relative to the .blend, and among the paths Blender's own path walk (BAT's) lists
    assert [added.source for added in obj.volray.added_channels] == ["//fields/gm.nii.gz", "//fields/wm.nii.gz"]
    listed = {os.path.normpath(path) for path in bpy.utils.blend_paths(absolute=True)}
    assert {str(path) for path in fields} <= listed
    bpy.ops.wm.read_homefile(app_template="")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    obj = bpy.data.objects["t1"]
    assert len(obj.volray.added_channels) == 2 and volray.addon.api.problem(obj) is None
    np.testing.assert_allclose(render_view(volray, obj, SIZE), before, atol=1e-6)
    # a file the .blend names that no longer fits is reported, not rendered
    _write_fields(tmp_path / "fields", ("other", "gm", "others"), affine=np.diag([SPACING, SPACING, 2 * SPACING, 1.0]))
    problem = volray.addon.api.problem(obj)
    assert problem is not None and "gm.nii.gz" in problem and "has spacing" in problem


def _final_frame(scene, path):
    scene.render.filepath = str(path)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_image(path)


@pytest.mark.parametrize("engine", ["VOLRAY", "CYCLES"])
def test_final_frames_show_the_added_channels(volray, fields, tmp_path, engine):
    for name in ("Cube", "Light"):
        bpy.data.objects.remove(bpy.data.objects[name])
    scene = bpy.context.scene
    scene.render.engine = "VOLRAY" if engine == "VOLRAY" else engine_id(engine)
    if engine == "CYCLES":
        scene.cycles.samples, scene.cycles.use_denoising = 4, False
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.render.film_transparent = True
    scene.view_settings.view_transform = "Standard"
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = "OPEN_EXR", "32", "RGBA"
    view, _ = view_matrices(volray)
    scene.camera.matrix_world = Matrix(np.linalg.inv(np.array(view)).tolist())
    obj = _three_fields(volray, fields)
    image = _final_frame(scene, tmp_path / "three.exr")
    obj.volray.channels[2].visible = False
    without = _final_frame(scene, tmp_path / "two.exr")
    assert image[..., 3].max() > 0.2
    assert without[..., 2].sum() < 0.9 * image[..., 2].sum()  # the added white matter shows in the frame
    if engine == "VOLRAY":
        obj.volray.channels[2].visible = True
        camera = scene.camera
        projection = camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=SIZE[0], y=SIZE[1])
        core = core_camera(volray, obj, np.linalg.inv(np.array(camera.matrix_world, dtype=np.float64)), projection)
        volume = volray.addon.api.volume_of(obj)
        styles = volray.addon.channels.styles(obj, volume)
        frame_settings = volray.addon.object_settings.settings_of(obj)
        expected = volray.addon.worker.call(
            lambda w: w.raycaster().render(volume, None, core, SIZE, frame_settings, channels=styles))
        np.testing.assert_allclose(image, expected, atol=1e-5)
