"""Volumes as objects: the import operator, the Python API, built-ins, and failures that leave
the scene as it was."""

from types import SimpleNamespace

import bpy
import numpy as np
import pytest


def _scene_state() -> dict:
    return {name: sorted(getattr(bpy.data, name).keys()) for name in ("objects", "meshes", "materials")} | {
        "scene": sorted(bpy.context.scene.objects.keys())}


def _check_box(obj, dims, spacing=(1, 1, 1), longest=1.0):
    size = np.array(dims, float) * spacing
    np.testing.assert_allclose(obj.dimensions, size / size.max() * longest, rtol=1e-6)
    mesh = obj.data
    assert (len(mesh.vertices), len(mesh.edges), len(mesh.polygons)) == (8, 12, 0)  # nothing to render elsewhere
    corners = np.array([v.co for v in mesh.vertices])
    np.testing.assert_allclose(corners.min(axis=0), -corners.max(axis=0), atol=1e-7)  # origin at the centre
    assert obj.display_type == "BOUNDS"


def test_operator_imports_a_raw_file(raw_volume):
    path, volume = raw_volume
    assert bpy.ops.volray.import_volume(filepath=str(path), dims=(48, 32, 24), dtype="uint8") == {"FINISHED"}
    obj = bpy.context.object
    assert obj.name == "blob" and obj.select_get() and obj.volray.is_volume
    _check_box(obj, (48, 32, 24))
    s = obj.volray
    assert s.source == str(path)  # the .blend is unsaved: absolute until it is saved
    assert tuple(s.dims) == (48, 32, 24) and s.dtype == "uint8"
    from bl_ext.user_default.volray.core.histogram import first_look

    look = first_look(volume)  # a file's first look: the window and ramp from its histogram
    assert tuple(s.window) == pytest.approx(look.window)
    assert isinstance(s.transfer_ramp, bpy.types.ColorRamp)
    np.testing.assert_allclose([(e.position, *e.color) for e in s.transfer_ramp.elements],
                               [(p.s, *p.color, p.alpha) for p in look.transfer_function.points], atol=1e-6)
    node = s.transfer_material.node_tree.nodes["VolRay Transfer Function"]
    assert node.bl_idname == "ShaderNodeValToRGB" and node.color_ramp == s.transfer_ramp
    assert obj.data.materials[0] == s.transfer_material  # so the Shader Editor shows the ramp


def test_api_import_with_spacing_and_real_size(volray, raw_volume):
    path, _ = raw_volume
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24), spacing=(1, 1, 2)),
                                         real_size=True, spacing_unit=0.01)
    _check_box(obj, (48, 32, 24), spacing=(1, 1, 2), longest=0.48)
    assert tuple(obj.volray.spacing) == (1, 1, 2)
    assert volray.addon.api.volume_of(obj).spacing == (1, 1, 2)


def test_the_voxels_stay_in_the_file(volray, raw_volume, tmp_path):
    path, _ = raw_volume
    big = tmp_path / "big.raw"
    np.random.default_rng(1).integers(0, 255, (96, 96, 96), dtype=np.uint8).tofile(big)
    volray.addon.api.import_volume(big, volray.addon.api.Hints(dims=(96, 96, 96)))
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    empty = tmp_path / "empty.blend"
    bpy.ops.wm.read_homefile(app_template="")
    bpy.ops.wm.save_as_mainfile(filepath=str(empty))
    assert blend.stat().st_size - empty.stat().st_size < 64 * 1024  # 884 KB of voxels are not in it


@pytest.mark.parametrize("name", ["marschner-lobb", "sphere", "tori"])
def test_builtins(volray, name):
    assert bpy.ops.volray.add_builtin(name=name) == {"FINISHED"}
    obj = bpy.context.object
    assert obj.volray.source == f"builtin:{name}"
    _check_box(obj, volray.addon.api.volume_of(obj).dims)


def test_path_is_relative_in_a_saved_file(volray, raw_volume, tmp_path):
    path, _ = raw_volume
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "saved.blend"))
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    assert obj.volray.source == "//data/blob.raw"


def _truncated(tmp_path):
    path = tmp_path / "short.raw"
    path.write_bytes(bytes(48 * 32 * 24 - 100))
    return path, "truncated"


def _missing(tmp_path):
    return tmp_path / "nowhere.raw", "no such file"


def _garbage(tmp_path):
    path = tmp_path / "garbage.pvm"
    path.write_bytes(b"\x00not a volume\xff" * 10)
    return path, "garbage.pvm"  # whatever the reader says, it names the file


@pytest.mark.parametrize("make", [_truncated, _missing, _garbage])
def test_a_bad_file_is_an_error_report_and_changes_nothing(volray, tmp_path, make):
    path, problem = make(tmp_path)
    before = _scene_state()
    with pytest.raises(RuntimeError) as info:  # how bpy.ops hands over an ERROR report
        bpy.ops.volray.import_volume(filepath=str(path), dims=(48, 32, 24) if path.suffix == ".raw" else (0, 0, 0))
    assert str(path) in str(info.value) and problem in str(info.value)
    with pytest.raises(volray.core.VolRayError, match=problem):
        volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24) if path.suffix == ".raw" else None))
    assert _scene_state() == before


def test_several_files_are_all_or_nothing(volray, raw_volume, tmp_path):
    path, _ = raw_volume
    before = _scene_state()
    with pytest.raises(volray.core.VolRayError, match="nowhere.raw"):
        volray.addon.api.import_volumes([path, tmp_path / "nowhere.raw"], volray.addon.api.Hints(dims=(48, 32, 24)))
    assert _scene_state() == before
    with pytest.raises(volray.core.SettingsError, match="hints must be an api.Hints"):
        volray.addon.api.import_volumes([path], (48, 32, 24))  # the dims alone, not a Hints
    assert _scene_state() == before
    made = volray.addon.api.import_volumes([path, path], volray.addon.api.Hints(dims=(48, 32, 24)))
    assert len(made) == 2
    # one file, one Volume: the ray caster uploads it once for both objects
    assert volray.addon.api.volume_of(made[0]) is volray.addon.api.volume_of(made[1])


def test_a_new_source_refits_the_box(volray, raw_volume):
    path, _ = raw_volume
    obj = volray.addon.api.import_volume(path, volray.addon.api.Hints(dims=(48, 32, 24)))
    obj.volray.spacing = (1, 3, 1)  # the hints are settings: the box follows
    _check_box(obj, (48, 32, 24), spacing=(1, 3, 1))
    obj.volray.box_size = 2.0
    _check_box(obj, (48, 32, 24), spacing=(1, 3, 1), longest=2.0)


class _Layout:
    """Stands in for a UILayout where no window exists: checks every property a panel names."""

    def __init__(self) -> None:
        self.calls = []

    def prop(self, data, name, **_):
        assert name in data.bl_rna.properties, name
        self.calls.append(name)

    def template_color_ramp(self, data, name, **_):
        assert isinstance(getattr(data, name), bpy.types.ColorRamp)
        self.calls.append(name)

    def panel(self, *_args, **_kw):
        return self, self

    def __getattr__(self, name):
        if name in ("row", "column", "box", "split"):
            return lambda *a, **k: self
        if name in ("label", "operator", "operator_menu_enum", "menu", "separator", "template_list"):
            return lambda *a, **k: SimpleNamespace()
        raise AttributeError(name)

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


def test_panels_draw(volray):
    obj = volray.addon.api.add_builtin("tori")
    context = SimpleNamespace(object=obj)
    drawn = []
    for panel in volray.addon.panels.CLASSES:
        assert panel.poll(context)
        layout = _Layout()
        fake = SimpleNamespace(layout=layout)
        fake.split_layout = lambda fake=fake, panel=panel: panel.split_layout(fake)
        panel.draw(fake, context)
        drawn += layout.calls
    for name in ("source", "color_ramp", "window", "opacity_unit", "classification", "compositing", "rays",
                 "samples", "jitter", "coherence", "shading", "filter", "gradient_opacity", "iso"):
        assert name in drawn


def test_a_header_naming_a_file_elsewhere_needs_the_preference(volray, raw_volume, tmp_path):
    path, volume = raw_volume
    header = tmp_path / "received" / "head.mhd"
    header.parent.mkdir()
    header.write_text(f"NDims = 3\nDimSize = 48 32 24\nElementType = MET_UCHAR\nElementDataFile = ../data/{path.name}\n")
    preferences = bpy.context.preferences.addons[volray.__name__].preferences
    assert preferences.allow_external_data is False  # off by default
    before = _scene_state()
    with pytest.raises(RuntimeError, match="head.mhd"):
        bpy.ops.volray.import_volume(filepath=str(header))
    assert _scene_state() == before
    preferences.allow_external_data = True
    try:
        assert bpy.ops.volray.import_volume(filepath=str(header)) == {"FINISHED"}
        np.testing.assert_array_equal(volray.addon.api.volume_of(bpy.context.object).data, volume.data)
    finally:
        preferences.allow_external_data = False


def test_a_raw_file_with_a_fixed_header_imports_with_header_bytes(volray, raw_volume, tmp_path):
    path, volume = raw_volume
    headed = tmp_path / "headed.raw"
    headed.write_bytes(b"H" * 209 + path.read_bytes())  # a 209-byte header the user knows of
    with pytest.raises(RuntimeError, match="headed.raw"):  # without the hint the sizes disagree
        bpy.ops.volray.import_volume(filepath=str(headed), dims=(48, 32, 24), dtype="uint8")
    assert bpy.ops.volray.import_volume(filepath=str(headed), dims=(48, 32, 24), dtype="uint8",
                                        header_bytes=209) == {"FINISHED"}
    obj = bpy.context.object
    assert obj.volray.header_bytes == 209
    np.testing.assert_array_equal(volray.addon.api.volume_of(obj).data, volume.data)


def _write_grey_png(path, pixels: np.ndarray) -> None:
    """An 8-bit greyscale PNG of (height, width) uint8 ``pixels``, written byte by byte (the
    test must not import OpenImageIO itself: the reader has to find it)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    height, width = pixels.shape
    rows = b"".join(b"\x00" + pixels[y].tobytes() for y in range(height))  # filter type 0 per row
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows))
                     + chunk(b"IEND", b""))


def test_a_folder_of_png_slices_reads_through_blenders_own_openimageio(volray, tmp_path):
    """PNG slices are read with OpenImageIO, which Blender brings (inside the bpy package of a
    bpy-only Python, not on its path): the folder imports with the slices' values."""
    import glob
    import os

    from bl_ext.user_default.volray.core.bundled import bundled_folders

    if not any(glob.glob(os.path.join(folder, "OpenImageIO")) for folder in bundled_folders()):
        pytest.skip("this Blender line's bpy package brings no OpenImageIO module")
    folder = tmp_path / "slices"
    folder.mkdir()
    depth, height, width = 4, 6, 8
    expected = (np.arange(depth * height * width).reshape(depth, height, width) * 2).astype(np.uint8)
    for z in range(depth):
        _write_grey_png(folder / f"slice_{z:03d}.png", expected[z])
    obj = volray.addon.api.import_volume(str(folder))
    volume = volray.addon.cache.load(*volray.addon.cache.key_of(obj))
    assert volume.dims == (width, height, depth)
    np.testing.assert_array_equal(np.asarray(volume.data), expected)
