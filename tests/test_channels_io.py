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
    # the same voxel counts at another spacing, or placed elsewhere, are another grid
    with pytest.raises(VolumeFormatError, match=r"^c: has spacing 1 1 2, a 1 1 1: channels share one grid"):
        stack_channels([a, Volume(FIELDS[..., 1], spacing=(1.0, 1.0, 2.0), name="c")])
    placed = Volume(FIELDS[..., 0], name="placed", metadata={"affine": np.eye(4).tolist()})
    moved = np.eye(4)
    moved[0, 3] = 5.0
    with pytest.raises(VolumeFormatError, match="moved: places its grid elsewhere"):
        stack_channels([placed, Volume(FIELDS[..., 1], name="moved", metadata={"affine": moved.tolist()})])
    # a file that gives no placement (a raw file) fits any grid of its dims and spacing
    assert stack_channels([placed, b]).channel_count == 2


def write_fields(folder: Path, names=("t1", "gm", "wm"), affine=None) -> list[Path]:
    """Three NIfTI files of one grid: a brain-like ball (uint8) and two tissue shells (0..1 float)."""
    import nibabel as nib

    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in (14, 16, 18)), indexing="ij")
    radius = np.sqrt(x**2 + y**2 + z**2)
    fields = [np.clip(255 * (1.2 - radius), 0, 255).astype(np.uint8),
              np.exp(-((radius - 0.75) / 0.12) ** 2).astype(np.float32),
              np.exp(-((radius - 0.4) / 0.15) ** 2).astype(np.float32)]
    paths = []
    for name, data in zip(names, fields, strict=True):
        path = folder / f"{name}.nii.gz"
        nib.save(nib.Nifti1Image(np.ascontiguousarray(data.transpose(2, 1, 0)),
                                 np.diag([1.5, 1.5, 1.5, 1.0]) if affine is None else affine), path)
        paths.append(path)
    return paths


# -- the CLI -----------------------------------------------------------------------------------
def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def write_tf(path: Path, colour, alpha: float = 0.5) -> str:
    path.write_text(json.dumps({"points": [{"s": 0.0, "color": colour, "alpha": 0.0},
                                           {"s": 1.0, "color": colour, "alpha": alpha}]}))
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


def test_the_cli_styles_each_channel_with_a_blend_a_weight_and_visibility(tmp_path):
    FIELDS.tofile(tmp_path / "a.raw")
    volume = ["--volume", "a.raw", "--dims", "7", "6", "5", "--dtype", "uint16", "--channels", "3",
              "--size", "16", "16", "--samples", "64", "--shading", "none", "--out", "a.npy"]

    def frame(*extra: str) -> np.ndarray:
        result = run_cli("render", *volume, *extra, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
        return np.load(tmp_path / "a.npy")

    media = frame()
    hidden = frame("--hide-channel", "2")
    np.testing.assert_array_equal(hidden, frame("--channel-weight", "2", "0"))  # a weightless channel is not seen
    assert np.abs(hidden - media).max() > 0.01
    additive = frame("--channel-blend", "2", "additive")
    assert np.abs(additive - media).max() > 0.01
    np.testing.assert_array_equal(frame("--channel-blend", "2", "additive", "--channel-weight", "2", "0"), hidden)
    assert np.abs(frame("--channel-blend", "3", "mip") - media).max() > 0.01
    for extra, message in ((["--channel-blend", "2", "glow"], "--channel-blend 2: blend must be one of"),
                           (["--channel-weight", "1", "-1"], "--channel-weight 1: weight must be"),
                           (["--hide-channel", "4"], "--hide-channel: channel 4 of"),
                           (["--channel-blend", "one", "mip"], "--channel-blend: channel one of")):
        failed = run_cli("render", *volume, *extra, cwd=tmp_path)
        assert failed.returncode == 2 and message in failed.stderr, failed.stderr


def test_the_cli_refuses_channel_options_for_one_channel(tmp_path):
    tf = write_tf(tmp_path / "t.json", [1, 1, 1])
    failed = run_cli("render", "--size", "8", "8", "--tf", tf, "--tf", tf, cwd=tmp_path)
    assert failed.returncode == 2 and "--tf: 2 given" in failed.stderr
    for extra in (["--channel-window", "1", "0", "1"], ["--channel-blend", "1", "additive"],
                  ["--channel-weight", "1", "2"], ["--hide-channel", "1"]):
        failed = run_cli("render", "--size", "8", "8", *extra, cwd=tmp_path)
        assert failed.returncode == 2 and f"{extra[0]}: " in failed.stderr and "has one channel" in failed.stderr


def test_the_cli_stacks_three_files_and_refuses_one_of_another_grid(tmp_path):
    t1, gm, wm = write_fields(tmp_path)
    tfs = [arg for i, (colour, alpha) in enumerate((([1, 1, 1], 0.02), ([1, 0.5, 0.2], 0.1), ([0.2, 0.4, 1], 0.5)))
           for arg in ("--tf", write_tf(tmp_path / f"{i}.json", colour, alpha))]
    base = ["--size", "24", "24", "--samples", "64", "--shading", "none"]
    common = [*base, *tfs, "--channel-window", "2", "0", "1", "--channel-window", "3", "0", "1"]
    result = run_cli("render", "--volume", str(t1), "--add-channel", str(gm), "--add-channel", str(wm), *common,
                     "--out", "three.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    three = np.load(tmp_path / "three.npy")
    one = run_cli("render", "--volume", str(t1), "--add-channel", str(gm), *base, *tfs[:4],
                  "--channel-window", "2", "0", "1", "--out", "two.npy", cwd=tmp_path)
    assert one.returncode == 0, one.stderr
    # the third field (blue) adds its colour
    assert three[..., 3].max() > 0.3 and three[..., 2].sum() > 1.2 * np.load(tmp_path / "two.npy")[..., 2].sum()
    moved = np.diag([1.5, 1.5, 1.5, 1.0])
    moved[:3, 3] = (10.0, 0.0, 0.0)
    (tmp_path / "other").mkdir()
    elsewhere = write_fields(tmp_path / "other", affine=moved)[1]
    coarser = write_fields(tmp_path / "other", names=("a", "b", "c"), affine=np.diag([1.5, 1.5, 3.0, 1.0]))[1]
    for path, problem in ((elsewhere, "places its grid elsewhere"), (coarser, "has spacing 1.5 1.5 3")):
        failed = run_cli("render", "--volume", str(t1), "--add-channel", str(path), "--out", "x.npy", cwd=tmp_path)
        assert failed.returncode == 2 and path.name in failed.stderr and problem in failed.stderr, failed.stderr
        assert not (tmp_path / "x.npy").exists()


@pytest.mark.skipif(not all(p.exists() for p in MNI), reason="the MNI template is not in ../shared/volumes")
def test_the_mni_template_renders_as_three_fields(tmp_path):
    result = run_cli("render", "--volume", str(MNI[0]), "--add-channel", str(MNI[1]), "--add-channel", str(MNI[2]),
                     "--size", "48", "48", "--samples", "128", "--rays", "1", "--out", "mni.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "unlit" not in result.stderr  # lit, each channel by its own gradient
    image = np.load(tmp_path / "mni.npy")
    # grey and white matter in their first-look colours: green and blue both show
    assert image[..., 3].max() > 0.5 and image[..., 1].max() > 0.1 and image[..., 2].max() > 0.1
    # with the README's transfer functions and windows, one per field
    tfs = [arg for name in ("t1", "gm", "wm") for arg in ("--tf", str(ROOT / "docs" / "tf" / f"mni-{name}.json"))]
    styled = run_cli("render", "--volume", str(MNI[0]), "--add-channel", str(MNI[1]), "--add-channel", str(MNI[2]),
                     *tfs, "--channel-window", "2", "0", "1", "--channel-window", "3", "0", "1", "--shading", "none",
                     "--size", "48", "48", "--samples", "128", "--out", "styled.npy", cwd=tmp_path)
    assert styled.returncode == 0, styled.stderr
    assert np.load(tmp_path / "styled.npy")[..., 3].max() > 0.3


def test_info_names_the_channels(tmp_path):
    import tifffile

    tifffile.imwrite(tmp_path / "h.tif", np.moveaxis(FIELDS, -1, 1), imagej=True,
                     metadata={"axes": "ZCYX", "Labels": ["dapi", "gfp", "rfp"] * 5})
    result = run_cli("info", "h.tif", cwd=tmp_path)
    assert result.returncode == 0 and "channels 3: dapi, gfp, rfp" in result.stdout, result.stdout
    described = json.loads(run_cli("info", "h.tif", "--json", cwd=tmp_path).stdout)
    assert described["channels"] == ["dapi", "gfp", "rfp"]


def test_the_readme_microscopy_volume_is_a_three_channel_hyperstack(tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    from make_microscopy_image import CHANNELS, make_cells, write_hyperstack

    path = write_hyperstack(tmp_path / "cells.tif", make_cells(np.random.default_rng(20)))
    volume = open_volume(path)
    assert [c.name for c in volume.channels] == [name for name, _ in CHANNELS]
    np.testing.assert_allclose([c.color for c in volume.channels], [colour for _, colour in CHANNELS], atol=1 / 255)
    # each field holds something of its own: the channels differ
    data = np.asarray(volume.data, dtype=np.float32)
    assert all(np.corrcoef(data[..., i].ravel(), data[..., j].ravel())[0, 1] < 0.5 for i, j in ((0, 1), (0, 2), (1, 2)))
    result = run_cli("render", "--volume", str(path), "--shading", "none", "--size", "32", "32", "--out", "c.npy",
                     cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    image = np.load(tmp_path / "c.npy")
    assert image[..., 3].max() > 0.3 and (image[..., :3].max(axis=(0, 1)) > 0.1).all()
