"""Volumes as a user's scenes make them: presets and the window they name, linked duplicates,
a DICOM series chosen file by file or as a folder, and the limits of the volume properties."""

import re

import bpy
import numpy as np
import pytest
from bpy_harness import view_matrices

SIZE = (24, 24)


def _ct_file(folder, name="ct.raw", dims=(20, 16, 12)):
    """A float32 raw CT in Hounsfield units: air around a soft-tissue blob with a bone core."""
    w, h, d = dims
    z, y, x = np.meshgrid(np.linspace(-1, 1, d), np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
    r = np.sqrt(x * x + y * y + z * z)
    hu = np.where(r < 0.3, 900.0, np.where(r < 0.8, 40.0, -1000.0)).astype(np.float32)
    folder.mkdir(exist_ok=True)
    path = folder / name
    hu.tofile(path)
    return path


def _render(volray, obj):
    view, projection = view_matrices(volray)
    image = volray.addon.api.render(obj, view, projection, SIZE)
    assert np.isfinite(image).all()
    return image


# --------------------------------------------------------------------------- presets


def test_each_preset_sets_the_window_its_description_names(volray, tmp_path):
    presets = volray.addon.presets
    obj = volray.addon.api.import_volume(_ct_file(tmp_path / "ct"),
                                         volray.addon.api.Hints(dims=(20, 16, 12), dtype="float32"))
    first_look = tuple(obj.volray.window)
    assert first_look != pytest.approx(presets.CT_WINDOW)  # the first look is the data's
    bpy.context.view_layer.objects.active = obj
    named_a_window = 0
    for key, chosen in presets.PRESETS.items():
        obj.volray.window, obj.volray.opacity_unit = first_look, 0.05
        assert bpy.ops.volray.apply_preset(preset=key) == {"FINISHED"}
        said = re.search(r"(-?\d+(?:\.\d+)?) \.\. (-?\d+(?:\.\d+)?) HU", chosen.description)
        expected = (float(said[1]), float(said[2])) if said else first_look
        assert tuple(obj.volray.window) == pytest.approx(expected), key
        assert chosen.window == (expected if said else None), key
        assert obj.volray.opacity_unit == 0.0, key  # the presets' alphas are per one voxel
        named_a_window += bool(said)
    assert named_a_window == 2  # CT bone and CT soft tissue
    assert presets.PRESETS["ct_bone"].window == (-1024.0, 3071.0)
    _render(volray, obj)


# --------------------------------------------------------------------------- linked duplicates


def _size(obj):
    """The object's box as the scene shows it (dimensions follow a mesh edit once evaluated)."""
    bpy.context.view_layer.update()
    return tuple(obj.dimensions)


def _duplicates(obj):
    """An Alt+D duplicate (the operator, sharing the mesh) and a copy sharing its data."""
    for other in bpy.context.view_layer.objects.selected:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.object.duplicate(linked=True) == {"FINISHED"}
    linked = bpy.context.view_layer.objects.active
    copied = obj.copy()
    bpy.context.scene.collection.objects.link(copied)
    assert linked is not obj and linked.data == obj.data == copied.data
    return linked, copied


def test_a_linked_duplicates_box_size_and_source_are_its_own(volray, raw_volume, tmp_path):
    api = volray.addon.api
    path, _ = raw_volume
    obj = api.import_volume(path, api.Hints(dims=(48, 32, 24)))
    size, mesh, image = _size(obj), obj.data, _render(volray, obj)
    linked, copied = _duplicates(obj)
    linked.volray.box_size = 2.0
    assert _size(linked) == pytest.approx(tuple(2 * v for v in size))
    assert _size(obj) == pytest.approx(size) and obj.volray.box_size == 1.0
    assert obj.data == mesh == copied.data != linked.data  # the changed one got a mesh of its own
    assert linked.data.materials[0] == obj.volray.transfer_material  # the ramp stays linked
    other = _ct_file(tmp_path / "other", dims=(10, 30, 12))
    copied.volray.dims = (10, 30, 12)
    copied.volray.dtype = "float32"
    copied.volray.source = str(other)
    assert api.problem(copied) is None and api.volume_of(copied).dims == (10, 30, 12)
    assert _size(copied) == pytest.approx((10 / 30, 1.0, 12 / 30), rel=1e-6)
    assert obj.volray.source == str(path) and tuple(obj.volray.dims) == (48, 32, 24)
    assert _size(obj) == pytest.approx(size) and copied.data != obj.data
    np.testing.assert_array_equal(_render(volray, obj), image)
    linked.volray.box_size = 1.0  # back to the original's box: nothing else changes
    assert _size(obj) == pytest.approx(size)


def test_an_unchanged_linked_duplicate_keeps_sharing(volray, raw_volume):
    path, _ = raw_volume
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    linked, _ = _duplicates(obj)
    volray.addon.api.reload(linked)  # the same box: no copy of the mesh
    linked.volray.box_size = 1.0
    assert linked.data == obj.data


# --------------------------------------------------------------------------- DICOM series


def _dicom_series(folder, data, description):
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(exist_ok=True)
    series = generate_uid()
    for k, img in enumerate(data):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID, ds.SeriesInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID, series
        ds.Modality, ds.SeriesDescription = "CT", description
        ds.Rows, ds.Columns = img.shape
        ds.PixelSpacing = [1.0, 1.0]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [0, 0, 1.5 * k]
        ds.InstanceNumber = k + 1
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit, ds.PixelRepresentation = 15, 0
        ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
        ds.PixelData = img.astype("<u2").tobytes()
        ds.save_as(folder / f"{description}{k:04d}.dcm", enforce_file_format=True)


def _series_data(depth):
    rng = np.random.default_rng(depth)
    return rng.integers(0, 3000, (depth, 12, 10)).astype(np.uint16)


def _scene_state():
    return {name: sorted(getattr(bpy.data, name).keys()) for name in ("objects", "meshes", "materials")}


def _import(folder, names=(), **options):
    return bpy.ops.volray.import_volume(directory=str(folder), files=[{"name": n} for n in names], **options)


def test_every_file_of_a_series_selected_makes_one_volume(volray, tmp_path):
    folder = tmp_path / "series"
    _dicom_series(folder, _series_data(9), "head")
    names = sorted(p.name for p in folder.iterdir())
    assert _import(folder, names) == {"FINISHED"}
    made = [o for o in bpy.data.objects if volray.addon.objects.is_volume(o)]
    assert len(made) == 1 and volray.addon.api.volume_of(made[0]).dims == (10, 12, 9)
    assert _import(folder, names[2:5]) == {"FINISHED"}  # several files: the series, once
    assert _import(folder, names[4:5]) == {"FINISHED"}  # one file: the series
    assert _import(folder, whole_folder=True) == {"FINISHED"}  # the folder
    made = [o for o in bpy.data.objects if volray.addon.objects.is_volume(o)]
    assert len(made) == 4 and {volray.addon.api.volume_of(o).dims for o in made} == {(10, 12, 9)}


def test_two_series_chosen_file_by_file_are_two_volumes(volray, tmp_path):
    folder = tmp_path / "two"
    _dicom_series(folder, _series_data(5), "head")
    _dicom_series(folder, _series_data(3), "scout")
    names = sorted(p.name for p in folder.iterdir())
    assert _import(folder, names) == {"FINISHED"}
    made = [o for o in bpy.data.objects if volray.addon.objects.is_volume(o)]
    assert sorted(volray.addon.api.volume_of(o).dims[2] for o in made) == [3, 5]


@pytest.mark.parametrize("other", ["series", "tiff"])
def test_an_ambiguous_folder_is_reported_naming_what_it_holds(volray, tmp_path, other):
    folder = tmp_path / "mixed"
    _dicom_series(folder, _series_data(5), "head")
    if other == "series":
        _dicom_series(folder, _series_data(3), "scout")
        words = ("2 DICOM series", "'head'", "'scout'", "5 file(s)", "3 file(s)")
    else:
        import tifffile

        tifffile.imwrite(folder / "stack.tif", _series_data(4).astype(np.uint8), photometric="minisblack")
        words = ("DICOM (5 file(s)", "TIFF (1 file(s), e.g. stack.tif)")
    before = _scene_state()
    with pytest.raises(RuntimeError) as info:
        _import(folder, whole_folder=True)
    for word in (*words, "mixed"):
        assert word in str(info.value), str(info.value)
    assert _scene_state() == before


# --------------------------------------------------------------------------- property limits


def test_every_opacity_unit_the_property_allows_renders(volray, raw_volume):
    api, transfer = volray.addon.api, volray.core.transfer
    path, _ = raw_volume
    obj = api.import_volume(path, api.Hints(dims=(48, 32, 24)))
    prop = obj.volray.bl_rna.properties["opacity_unit"]
    assert (prop.hard_min, prop.hard_max) == (0.0, np.float32(transfer.MAX_UNIT))
    tiny = float(np.nextafter(np.float32(0), np.float32(1)))
    for value in (prop.hard_min, 1e-6, transfer.MIN_UNIT, 5e-7, tiny, 0.01, prop.hard_max):
        obj.volray.opacity_unit = value
        assert api.problem(obj) is None, value
        unit = api.transfer_function(obj).unit
        assert unit is None if value == 0 else transfer.MIN_UNIT <= unit <= transfer.MAX_UNIT
        _render(volray, obj)
    obj.volray.opacity_unit = 1e-6  # stored as 9.99999997e-07: the core's minimum
    assert np.float32(obj.volray.opacity_unit) == np.float32(1e-6)
    assert api.transfer_function(obj).unit == transfer.MIN_UNIT


@pytest.mark.parametrize("shading", ["phong", "gooch"])
def test_every_value_window_the_property_allows_renders_lit(volray, raw_volume, shading):
    api, limit = volray.addon.api, volray.core.transfer.MAX_WINDOW
    path, _ = raw_volume
    obj = api.import_volume(path, api.Hints(dims=(48, 32, 24)))
    obj.volray.shading = shading
    prop = obj.volray.bl_rna.properties["window"]
    assert (prop.hard_min, prop.hard_max) == (np.float32(-limit), np.float32(limit))
    for window in ((-1e20, 1e20), (prop.hard_min, prop.hard_max), (0.0, 1e-30)):
        obj.volray.window = window
        assert api.problem(obj) is None, window
        _render(volray, obj)
    obj.volray.window = (-1e38, 1e38)  # clamped to the property's limits, as a user's typing is
    assert tuple(obj.volray.window) == (prop.hard_min, prop.hard_max)
