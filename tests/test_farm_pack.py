"""Packed jobs: Blender Asset Tracer (``bat pack``, the packer of Flamenco's submission add-on)
finds every file a .blend's VolRay volumes read (a one-file volume, a MetaImage header and its
raw data file, a folder of DICOM slices outside the project, which BAT relocates and so must
rewrite the path of, numbered TIFF slices named by a pattern) and the packed .blend renders the same frame from another folder with
the originals gone. And a .blend saved after a composited render opens in a Blender without
VolRay (as BAT opens every file, with --factory-startup) with no VolRay error.

Each step is a tools/blender process (the bpy-only environment of one Blender line) with the
extension zip installed in a temporary Blender user folder.
"""

import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import farm  # noqa: E402

pytest.importorskip("blender_asset_tracer")


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """(folder, user, scene.blend, its data files, the pack's folder, bat's output)."""
    root = tmp_path_factory.mktemp("pack")
    user = root / "blender-user"
    farm.install_extension(farm.extension_zip(), user)
    project = root / "project"
    volumes = farm.write_volumes(project / "data")
    outside = root / "scans" / "ct"  # outside the project: BAT relocates it and rewrites its path
    outside.parent.mkdir()
    shutil.move(volumes["DICOM folder"], outside)
    volumes["DICOM folder"] = outside
    blend = project / "scene.blend"
    farm.make_scene(blend, list(volumes.values()), user, engine="BLENDER_WORKBENCH")
    result = farm.bat_pack(blend, root / "pack", project, user)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return root, user, blend, volumes, root / "pack", result


def _render_frame(blend: Path, out: Path, user: Path) -> np.ndarray:
    result = farm.run_blender("-b", str(blend), "-o", str(out / "frame_###"), "-F", "OPEN_EXR", "-f", "1", user=user)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert f"Saved: '{out / 'frame_001.exr'}'" in result.stdout
    return farm.read_exr(out / "frame_001.exr")


def test_bat_packs_every_file_the_volumes_read(packed):
    root, _user, _blend, volumes, pack, _result = packed
    files = {p.relative_to(pack).as_posix() for p in pack.rglob("*") if p.is_file()}
    assert {"scene.blend", "data/blob_16x12x10_uint8.raw", "data/shell.mhd", "data/shell.raw"} <= files
    slices = {p.name for p in volumes["DICOM folder"].iterdir()}
    assert len(slices) == 10
    assert {f"_outside_project/ct/{name}" for name in slices} <= files  # relocated, so rewritten
    assert {f"data/slices/img_{k}.tif" for k in range(1, 11)} <= files


def test_the_packed_blend_renders_the_same_frame_from_another_folder(packed):
    root, user, blend, volumes, pack, _result = packed
    local = _render_frame(blend, root / "local", user)
    assert local[..., 3].max() > 0.5 and np.ptp(local[..., :3]) > 0.05  # a picture, not an empty frame
    moved = root / "elsewhere" / "job"
    moved.parent.mkdir()
    shutil.copytree(pack, moved)
    hidden = root / "originals-gone"
    shutil.move(root / "project", hidden)  # the packed .blend must not reach the originals
    shutil.move(root / "scans", hidden / "scans")
    try:
        from_pack = _render_frame(moved / "scene.blend", root / "from-pack", user)
        listed = farm.run_blender("-b", str(moved / "scene.blend"), "--python-expr", LIST_SOURCES, user=user)
    finally:
        shutil.move(hidden / "scans", root / "scans")
        shutil.move(hidden, root / "project")
    assert float(np.sqrt(np.mean((from_pack - local) ** 2))) < 1e-3
    sources = dict(line.split("\t")[1:] for line in listed.stdout.splitlines() if line.startswith("SOURCE\t"))
    assert sources == {"blob_16x12x10_uint8": "//data/blob_16x12x10_uint8.raw", "shell": "//data/shell.mhd",
                       "ct": "//_outside_project/ct", "img_*": "//data/slices/img_*.tif"}, listed.stdout[-2000:]


LIST_SOURCES = ("import bpy\nfor o in bpy.data.objects:\n    if o.volray.is_volume: "
                "print('SOURCE', o.name, o.volray.source, sep='\\t')")


def test_a_saved_file_opens_without_volray_and_no_volray_error(packed):
    root, user, blend, _volumes, pack, result = packed
    assert "VOLRAY" not in result.stdout + result.stderr  # BAT opened it without the add-on
    for path in (blend, pack / "scene.blend"):
        opened = farm.run_blender("-b", "--factory-startup", str(path), "--python-expr",
                                  "import bpy; print('SCENES', sorted(s.name for s in bpy.data.scenes))", user=user)
        assert opened.returncode == 0 and "SCENES" in opened.stdout, opened.stdout[-2000:] + opened.stderr[-2000:]
        assert "VOLRAY" not in opened.stdout + opened.stderr and "not available" not in opened.stdout


def test_a_missing_data_file_fails_a_command_line_render_naming_the_file(packed):
    """blender -b copy.blend -f 1,2 (a farm task) where the volume's file is missing: Blender
    itself would print the error and exit 0, so VolRay ends the process with status 1 before
    the frame is written; with Skip Invalid Volumes the frames render without that volume."""
    root, user, blend, _volumes, _pack, _result = packed
    copy = root / "copy-without-data" / "scene.blend"
    copy.parent.mkdir()
    shutil.copy(blend, copy)  # its //data/... files are not beside it
    out = root / "copy-frames"
    failed = farm.run_blender("-b", str(copy), "-o", str(out / "#"), "-F", "OPEN_EXR", "-f", "1,2", user=user)
    assert failed.returncode == 1, failed.stdout[-2000:] + failed.stderr[-2000:]
    assert f"{copy.parent / 'data'}{os.sep}" in failed.stderr and "frame 1 of scene" in failed.stderr, failed.stderr
    assert not out.exists() or not list(out.iterdir())
    skipped = farm.run_blender("-b", str(copy), "--python-expr", "import bpy; bpy.context.scene.volray.skip_invalid = True",
                               "-o", str(out / "#"), "-F", "OPEN_EXR", "-f", "1,2", user=user)
    assert skipped.returncode == 0, skipped.stdout[-2000:] + skipped.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["1.exr", "2.exr"]
