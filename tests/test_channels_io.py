"""Readers that keep channels (ImageJ hyperstacks, OME-TIFF, NRRD and NIfTI vector axes, VTK
components, interleaved raw), MRC maps, and the CLI's channel options."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_VOLUMES
from vtk_files import write_legacy, write_vti

from core.errors import VolumeFormatError
from core.io import open_volume, sniff_format
from core.volume import Volume, stack_channels

ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(7)
FIELDS = (RNG.random((5, 6, 7, 3)) * 60000).astype(np.uint16)  # (z, y, x, channel)
MNI = [SHARED_VOLUMES / f"mni_icbm152_{name}_tal_nlin_sym_09a_converted.nii.gz" for name in ("t1", "gm", "wm")]


def test_an_imagej_hyperstack_keeps_its_channels_names_and_colours(tmp_path):
    import tifffile

    luts = [np.zeros((3, 256), np.uint8) for _ in range(3)]
    for index, lut in enumerate(luts):
        lut[index] = np.arange(256)
    path = tmp_path / "cells.tif"
    tifffile.imwrite(path, np.moveaxis(FIELDS, -1, 1), imagej=True, resolution=(2.0, 2.0),
                     metadata={"axes": "ZCYX", "Labels": ["dapi", "gfp", "rfp"] * 5, "LUTs": luts, "spacing": 2.0})
    volume = open_volume(path)
    assert volume.channel_count == 3 and volume.dims == (7, 6, 5)
    assert volume.spacing == pytest.approx((0.5, 0.5, 2.0))
    assert [c.name for c in volume.channels] == ["dapi", "gfp", "rfp"]
    assert [c.color for c in volume.channels] == [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    np.testing.assert_array_equal(volume.data, FIELDS)


def test_an_ome_tiff_keeps_its_channel_axis_and_names(tmp_path):
    import tifffile

    path = tmp_path / "cells.ome.tif"
    tifffile.imwrite(path, np.moveaxis(FIELDS, -1, 0), ome=True,
                     metadata={"axes": "CZYX", "Channel": {"Name": ["nuclei", "membrane", "actin"]}})
    volume = open_volume(path)
    assert [c.name for c in volume.channels] == ["nuclei", "membrane", "actin"]
    np.testing.assert_array_equal(volume.data, FIELDS)


@pytest.mark.parametrize("first", [True, False])
def test_a_nrrd_vector_axis_is_the_channels(tmp_path, first):
    import nrrd

    # pynrrd's arrays are indexed (x, y, z) with x fastest in the file
    data = np.transpose(FIELDS, (2, 1, 0, 3))
    kinds = ["space", "space", "space", "RGB-color"]
    if first:
        data, kinds = np.moveaxis(data, -1, 0), ["vector", "space", "space", "space"]
    nrrd.write(str(tmp_path / "v.nrrd"), np.ascontiguousarray(data), {"kinds": kinds, "encoding": "gzip"})
    volume = open_volume(tmp_path / "v.nrrd")
    assert volume.dims == (7, 6, 5) and volume.channel_count == 3
    expected = ["channel 1", "channel 2", "channel 3"] if first else ["R", "G", "B"]
    assert [c.name for c in volume.channels] == expected
    if not first:
        assert volume.channels[2].color == (0.0, 0.0, 1.0)
    np.testing.assert_array_equal(volume.data, FIELDS)


def test_a_nrrd_whose_extra_axis_is_space_is_refused(tmp_path):
    import nrrd

    nrrd.write(str(tmp_path / "s.nrrd"), np.zeros((3, 4, 5, 6), np.uint8), {"kinds": ["space"] * 4})
    with pytest.raises(VolumeFormatError, match="channels on its first or last axis"):
        open_volume(tmp_path / "s.nrrd")


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz"])
def test_a_nifti_vector_axis_is_the_channels(tmp_path, suffix):
    import nibabel as nib

    data = np.transpose(FIELDS, (2, 1, 0, 3))[:, :, :, None, :].astype(np.float32)
    image = nib.Nifti1Image(data, np.diag([1.0, 2.0, 3.0, 1.0]))
    image.header.set_intent("vector")
    nib.save(image, tmp_path / f"v{suffix}")
    volume = open_volume(tmp_path / f"v{suffix}")
    assert volume.channel_count == 3 and volume.spacing == (1.0, 2.0, 3.0)
    np.testing.assert_array_equal(volume.data, FIELDS.astype(np.float32))


@pytest.mark.parametrize("writer", [write_legacy, write_vti])
def test_vtk_components_are_channels(tmp_path, writer):
    path = tmp_path / ("a.vtk" if writer is write_legacy else "a.vti")
    writer(path, {"field": FIELDS.astype(np.float32)})
    volume = open_volume(path)
    assert [c.name for c in volume.channels] == ["field 1", "field 2", "field 3"]
    np.testing.assert_array_equal(volume.data, FIELDS.astype(np.float32))


def test_raw_channels_are_interleaved(tmp_path):
    FIELDS.tofile(tmp_path / "a.raw")
    volume = open_volume(tmp_path / "a.raw", dims=(7, 6, 5), dtype="uint16", channels=3)
    np.testing.assert_array_equal(volume.data, FIELDS)
    with pytest.raises(VolumeFormatError, match="size mismatch"):
        open_volume(tmp_path / "a.raw", dims=(7, 6, 5), dtype="uint16")
    with pytest.raises(VolumeFormatError, match="channels must be an integer in 1..8"):
        open_volume(tmp_path / "a.raw", dims=(7, 6, 5), dtype="uint16", channels=9)


def test_an_mrc_map_keeps_its_units_and_looks_at_its_sigma_levels(tmp_path):
    import mrcfile

    density = RNG.normal(0.0, 1.0, (6, 7, 8)).astype(np.float32)
    density[2:4, 2:5, 3:6] += 8.0
    with mrcfile.new(tmp_path / "map.mrc") as mrc:
        mrc.set_data(density)
        mrc.voxel_size = (1.5, 1.5, 2.0)
    assert sniff_format(tmp_path / "map.mrc") == "mrc"
    volume = open_volume(tmp_path / "map.mrc")
    np.testing.assert_array_equal(volume.data, density)  # no normalisation
    assert volume.spacing == (1.5, 1.5, 2.0) and volume.dims == (8, 7, 6)
    mean, rms = float(density.mean(dtype=np.float64)), float(density.std(dtype=np.float64))
    assert volume.window == pytest.approx((mean, min(mean + 5 * rms, float(density.max()))))
    from core.histogram import first_look

    assert first_look(volume).window == pytest.approx(volume.window)
    # int16 maps keep their values (held unsigned plus an offset, as every reader does)
    with mrcfile.new(tmp_path / "int.map") as mrc:
        mrc.set_data((density * 100).astype(np.int16))
    assert open_volume(tmp_path / "int.map").value_range() == (float((density * 100).astype(np.int16).min()),
                                                               float((density * 100).astype(np.int16).max()))


def test_an_mrc_map_with_swapped_axes_is_put_in_x_y_z_order(tmp_path):
    import mrcfile

    density = RNG.random((6, 7, 8)).astype(np.float32)  # stored (sections, rows, columns)
    with mrcfile.new(tmp_path / "swap.mrc") as mrc:
        mrc.set_data(density)
        mrc.header.mapc, mrc.header.mapr, mrc.header.maps = 3, 2, 1  # columns run along z
    volume = open_volume(tmp_path / "swap.mrc")
    np.testing.assert_array_equal(volume.data, np.transpose(density, (2, 1, 0)))


def test_a_broken_mrc_map_is_one_clear_error(tmp_path):
    path = tmp_path / "bad.mrc"
    path.write_bytes(b"\0" * 208 + b"MAP " + b"\0" * 100)
    with pytest.raises(VolumeFormatError, match="bad.mrc"):
        open_volume(path)


def test_stacked_channels_share_a_grid():
    a = Volume(FIELDS[..., 0], name="a")
    b = Volume(FIELDS[..., 1].astype(np.float32), name="b")
    both = stack_channels([a, b])
    assert [c.name for c in both.channels] == ["a", "b"] and both.data.dtype == np.float32
    with pytest.raises(VolumeFormatError, match="one grid"):
        stack_channels([a, Volume(FIELDS[1:, :, :, 0])])


# -- the CLI -----------------------------------------------------------------------------------
def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def write_tf(path: Path, colour) -> str:
    path.write_text(json.dumps({"points": [{"s": 0.0, "color": colour, "alpha": 0.0},
                                           {"s": 1.0, "color": colour, "alpha": 0.5}]}))
    return str(path)


def test_the_cli_renders_raw_channels_with_a_tf_and_window_each(tmp_path):
    FIELDS.tofile(tmp_path / "a.raw")
    volume = ["--volume", "a.raw", "--dims", "7", "6", "5", "--dtype", "uint16", "--channels", "3",
              "--size", "16", "16", "--samples", "64", "--shading", "none"]
    tfs = [arg for i, colour in enumerate(([1, 0, 0], [0, 1, 0], [0, 0, 1]))
           for arg in ("--tf", write_tf(tmp_path / f"{i}.json", colour))]
    result = run_cli("render", *volume, *tfs, "--channel-window", "2", "0", "30000", "--out", "a.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    image = np.load(tmp_path / "a.npy")
    assert image[..., 3].max() > 0.1 and (image[..., :3].max(axis=(0, 1)) > 0.01).all()
    # a mismatch names the option and exits 2
    for extra, option in ((tfs[:4], "--tf: 2 given"), (["--channel-window", "4", "0", "1"], "--channel-window"),
                          (["--channel-window", "0", "0", "1"], "--channel-window")):
        failed = run_cli("render", *volume, *extra, cwd=tmp_path)
        assert failed.returncode == 2 and option in failed.stderr, failed.stderr


def test_the_cli_refuses_channel_options_for_one_channel(tmp_path):
    tf = write_tf(tmp_path / "t.json", [1, 1, 1])
    failed = run_cli("render", "--size", "8", "8", "--tf", tf, "--tf", tf, cwd=tmp_path)
    assert failed.returncode == 2 and "--tf: 2 given" in failed.stderr
    failed = run_cli("render", "--size", "8", "8", "--channel-window", "1", "0", "1", cwd=tmp_path)
    assert failed.returncode == 2 and "--channel-window" in failed.stderr


@pytest.mark.skipif(not all(p.exists() for p in MNI), reason="the MNI template is not in ../shared/volumes")
def test_the_mni_template_renders_as_three_fields(tmp_path):
    result = run_cli("render", "--volume", str(MNI[0]), "--add-channel", str(MNI[1]), "--add-channel", str(MNI[2]),
                     "--size", "48", "48", "--samples", "128", "--rays", "1", "--out", "mni.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "unlit" not in result.stderr  # lit, each channel by its own gradient
    image = np.load(tmp_path / "mni.npy")
    # grey and white matter in their first-look colours: green and blue both show
    assert image[..., 3].max() > 0.5 and image[..., 1].max() > 0.1 and image[..., 2].max() > 0.1


def test_info_names_the_channels(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "h.tif", np.moveaxis(FIELDS, -1, 1), imagej=True,
                     metadata={"axes": "ZCYX", "Labels": ["dapi", "gfp", "rfp"] * 5})
    result = run_cli("info", "h.tif", cwd=tmp_path)
    assert result.returncode == 0 and "channels 3: dapi, gfp, rfp" in result.stdout, result.stdout
    described = json.loads(run_cli("info", "h.tif", "--json", cwd=tmp_path).stdout)
    assert described["channels"] == ["dapi", "gfp", "rfp"]
