"""Time series: the steps of 4D files and numbered files, the frame -> step mapping, the step
cache and its prefetch, and the CLI's --time and info listing."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from core import VolumeFormatError
from core.errors import SettingsError
from core.io import open_volume, time_points
from core.series import (
    Playback,
    StepCache,
    StepTime,
    blend,
    open_series,
    step_at,
    time_of,
)
from core.volume import Volume

DIMS = (24, 20, 16)  # W H D


def blob(t: int, dims=DIMS) -> np.ndarray:
    """(D, H, W) uint8: a blob that moves along x with t (each step differs)."""
    w, h, d = dims
    z, y, x = np.mgrid[0:d, 0:h, 0:w]
    return (255 * np.exp(-((x - 5 - 3 * t) ** 2 + (y - 10) ** 2 + (z - 8) ** 2) / 20.0)).astype(np.uint8)


def raw_series(folder, count: int, dims=DIMS, name="frame_{:04d}.raw"):
    folder.mkdir(exist_ok=True)
    paths = []
    for t in range(count):
        path = folder / name.format(t + 1)
        blob(t % 7, dims).tofile(path)
        paths.append(path)
    return paths


# -- frames to steps --------------------------------------------------------------------------
def indices(count, frames, **playback):
    return [step_at(f, count, Playback(**playback)).first for f in frames]


def test_hold_shows_the_first_and_last_step_beyond_the_ends():
    assert indices(4, range(-1, 8)) == [0, 0, 0, 1, 2, 3, 3, 3, 3]


def test_loop_wraps_to_the_first_step():
    assert indices(3, range(1, 9), mode="loop") == [0, 1, 2, 0, 1, 2, 0, 1]
    assert indices(3, [0, -1, -2], mode="loop") == [2, 1, 0]  # before the start too


def test_pingpong_plays_back_and_forth_without_repeating_the_ends():
    assert indices(4, range(1, 12), mode="pingpong") == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2]
    assert indices(1, range(1, 4), mode="pingpong") == [0, 0, 0]


def test_start_offset_and_frames_per_step():
    assert indices(5, range(10, 18), start=10, frames_per_step=2) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert indices(5, range(1, 4), offset=2) == [2, 3, 4]
    # thirds of a frame add up to whole steps, not 0.9999
    assert indices(4, [1, 4, 7], frames_per_step=3) == [0, 1, 2]


def test_blending_mixes_the_two_steps_a_frame_lies_between():
    assert step_at(2, 4, Playback(frames_per_step=4, blend=True)) == StepTime(0, 1, 0.25)
    assert step_at(5, 4, Playback(frames_per_step=4, blend=True)) == StepTime(1, 1, 0.0)
    assert step_at(3.5, 3, Playback(mode="loop", blend=True)) == StepTime(2, 0, 0.5)  # wraps to step 0
    held = step_at(30, 3, Playback(blend=True))
    assert (held.first, held.weight) == (2, 0.0)
    back = step_at(4.5, 3, Playback(mode="pingpong", blend=True))  # position 3.5: back from 2 towards 1
    assert (back.first, back.second) == (0, 1) and back.weight == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [{"frames_per_step": 0}, {"mode": "bounce"}, {"start": float("nan")}])
def test_impossible_playback_is_refused_by_name(bad):
    with pytest.raises(SettingsError, match=next(iter(bad)).split("_")[0]):
        Playback(**bad)


def test_a_time_is_a_step_or_a_fraction_between_two():
    assert time_of(2, 5) == StepTime(2, 2)
    assert time_of(2.25, 5) == StepTime(2, 3, 0.25)
    for bad in (-0.5, 4.5, float("nan")):
        with pytest.raises(SettingsError, match=r"--time .* out of range.*5 steps"):
            time_of(bad, 5)


# -- the steps of files ---------------------------------------------------------------------
def test_numbered_raw_files_a_folder_and_a_pattern_are_the_same_series(tmp_path):
    paths = raw_series(tmp_path / "run", 12)
    (tmp_path / "run" / "notes.txt").write_text("not a step")
    by_file = open_series(paths[0], dims=DIMS)
    by_pattern = open_series(tmp_path / "run" / "frame_*.raw", dims=DIMS)
    by_folder = open_series(tmp_path / "run", dims=DIMS)
    listed = open_series([paths[3], paths[1], paths[2]], dims=DIMS)
    for series in (by_file, by_pattern, by_folder):
        assert [s.path for s in series.steps] == paths  # frame_0010 after frame_0009
    assert [s.path for s in listed.steps] == paths[1:4]
    for k in (0, 9):
        np.testing.assert_array_equal(by_file.read(k).data, open_volume(paths[k], dims=DIMS).data)


def test_a_folder_of_volumes_opened_as_one_volume_says_it_is_a_series(tmp_path):
    raw_series(tmp_path / "run", 2, name="scan_{:03d}.nrrd")
    with pytest.raises(VolumeFormatError, match=r"2 volume file\(s\) \(e.g. scan_001.nrrd\).*time series"):
        open_volume(tmp_path / "run")


def test_nrrd_headers_beside_their_data_files_are_the_steps(tmp_path):
    folder = tmp_path / "nhdr"
    folder.mkdir()
    for t in range(3):
        blob(t).tofile(folder / f"scan_{t:03d}.raw")
        (folder / f"scan_{t:03d}.nhdr").write_text(
            f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: {' '.join(map(str, DIMS))}\nencoding: raw\n"
            f"data file: scan_{t:03d}.raw\n")
    series = open_series(folder)
    assert [s.path.name for s in series.steps] == ["scan_000.nhdr", "scan_001.nhdr", "scan_002.nhdr"]
    np.testing.assert_array_equal(series.read(2).data, blob(2))


def test_a_4d_nifti_is_one_step_per_time_point(tmp_path):
    nib = pytest.importorskip("nibabel")
    four = np.stack([blob(t) for t in range(4)])  # (T, D, H, W)
    for name in ("four.nii", "four.nii.gz"):
        nib.save(nib.Nifti1Image(four.transpose(3, 2, 1, 0).copy(), np.eye(4)), tmp_path / name)
        series = open_series(tmp_path / name)
        assert [(s.path.name, s.time_index) for s in series.steps] == [(name, t) for t in range(4)]
        for t in range(4):
            np.testing.assert_array_equal(series.read(t).data, open_volume(tmp_path / name, time_index=t).data)
            np.testing.assert_array_equal(series.read(t).data, blob(t))


@pytest.mark.parametrize("options", [{"metadata": {"axes": "TZYX"}}, {"metadata": {"axes": "TZYX"}, "compression": "zlib"},
                                     {"imagej": True, "metadata": {"axes": "TZYX", "spacing": 2.0}}],
                         ids=["ome", "ome-zlib", "imagej"])
def test_a_tiff_with_t_is_one_step_per_time_point(tmp_path, options):
    tifffile = pytest.importorskip("tifffile")
    four = np.stack([blob(t) for t in range(5)])
    path = tmp_path / ("four.ome.tif" if "imagej" not in options else "four.tif")
    tifffile.imwrite(path, four, **options)
    series = open_series(path)
    assert len(series) == 5
    for t in range(5):
        volume = series.read(t)
        np.testing.assert_array_equal(volume.data, blob(t))
        assert volume.dims == DIMS and volume.metadata["time_points"] == 5
    if "imagej" in options:
        assert series.read(0).spacing[2] == 2.0


def test_a_dicom_series_with_temporal_positions_is_one_step_per_position(tmp_path):
    pytest.importorskip("pydicom")
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder, uid = tmp_path / "4dct", generate_uid()
    folder.mkdir()
    steps = [blob(t).astype(np.uint16) * 10 for t in range(3)]
    for t, data in enumerate(steps):
        for k in range(len(data)):
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = CTImageStorage, generate_uid()
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds = Dataset()
            ds.file_meta = meta
            ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
            ds.SeriesInstanceUID, ds.Modality = uid, "CT"
            ds.Rows, ds.Columns = data.shape[1:]
            ds.PixelSpacing, ds.SliceThickness = [1.0, 1.0], 1.0
            ds.ImageOrientationPatient = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
            ds.ImagePositionPatient = [0.0, 0.0, float(k)]  # every time point at the same places
            ds.TemporalPositionIdentifier = t + 1
            ds.InstanceNumber = t * 100 + k + 1
            ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
            ds.BitsAllocated = ds.BitsStored = 16
            ds.HighBit, ds.PixelRepresentation = 15, 0
            ds.PixelData = data[k].astype("<u2").tobytes()
            ds.save_as(folder / f"IM{t}_{k:03d}.dcm", enforce_file_format=True)
    series = open_series(folder)
    assert [(s.path, s.time_index) for s in series.steps] == [(folder, t) for t in range(3)]
    for t in range(3):
        np.testing.assert_array_equal(series.read(t).data, steps[t])
    np.testing.assert_array_equal(open_volume(folder).data, steps[0])  # one volume: the first time point
    assert open_volume(folder).metadata["time_points"] == 3
    with pytest.raises(VolumeFormatError, match="time_index 3 is out of range"):
        open_volume(folder, time_index=3)


def test_an_openvdb_sequence_is_numbered_files(tmp_path):
    from core.io.vdb import find_openvdb

    vdb = find_openvdb()
    if vdb is None:
        pytest.skip("the openvdb module is not importable (comes with Blender/bpy)")
    dense = [(blob(t).astype(np.float32) / 255 + 0.01).transpose(2, 1, 0).copy() for t in range(3)]  # (x, y, z)
    for t, values in enumerate(dense):
        grid = vdb.FloatGrid()
        grid.copyFromArray(values)
        grid.name = "density"
        vdb.write(str(tmp_path / f"smoke_{t + 1:04d}.vdb"), grids=[grid])
    series = open_series(tmp_path / "smoke_0001.vdb")
    assert [s.path.name for s in series.steps] == [f"smoke_{t:04d}.vdb" for t in (1, 2, 3)]
    for t in range(3):
        np.testing.assert_allclose(series.read(t).data, dense[t].transpose(2, 1, 0))
    # a cache whose smoke grows: every frame is densified over the box that holds them all
    for t, side in enumerate((4, 6, 9)):
        values = np.zeros((side, side + 1, side + 2), np.float32)
        values[...] = t + 1.0
        grid = vdb.FloatGrid()
        grid.copyFromArray(values, ijk=(-t, 0, t))
        grid.name = "density"
        vdb.write(str(tmp_path / f"grow_{t + 1:04d}.vdb"), grids=[grid])
    growing = open_series(tmp_path / "grow_0001.vdb")
    steps = [growing.read(t) for t in range(3)]
    assert {v.dims for v in steps} == {(9, 10, 13)}  # x -2..6, y 0..9, z 0..12
    first = steps[0].data  # its own voxels where they lie in the union box, background elsewhere
    assert first[0:6, 0:5, 2:6].min() == 1.0 and first.sum() == 4 * 5 * 6
    assert steps[2].data.max() == 3.0 and steps[2].metadata["index_min"] == [-2, 0, 0]


def test_an_mrc_stack_of_volumes_is_one_step_per_volume(tmp_path):
    """An MRC stack of volumes (space group 401, nz / mz volumes) is a series; an uncompressed
    one is mapped, so a step claims and reads one volume's bytes."""
    import mrcfile

    four = np.stack([blob(t) for t in range(3)]).astype(np.float32)
    with mrcfile.new(tmp_path / "stack.mrcs") as mrc:
        mrc.set_data(four)  # 4D data: a stack of volumes
        assert mrc.is_volume_stack()
    assert time_points(tmp_path / "stack.mrcs") == 3
    series = open_series(tmp_path / "stack.mrcs")
    assert len(series) == 3
    for t in range(3):
        step = series.read(t)
        assert step.metadata["time_index"] == t and step.dims == DIMS[:3]
        np.testing.assert_array_equal(step.data, blob(t).astype(np.float32))
    with pytest.raises(VolumeFormatError, match="stack.mrcs: time_index 3 is out of range"):
        open_volume(tmp_path / "stack.mrcs", time_index=3)
    with mrcfile.new(tmp_path / "one.mrc") as mrc:
        mrc.set_data(four[0])
    assert time_points(tmp_path / "one.mrc") == 1


def test_a_nrrd_whose_last_axis_is_time(tmp_path):
    four = np.stack([blob(t) for t in range(3)])
    header = (f"NRRD0004\ntype: uint8\ndimension: 4\nsizes: {' '.join(map(str, DIMS))} 3\n"
              "kinds: domain domain domain time\nencoding: raw\n\n").encode()
    (tmp_path / "four.nrrd").write_bytes(header + four.tobytes())
    series = open_series(tmp_path / "four.nrrd")
    assert len(series) == 3
    for t in range(3):
        np.testing.assert_array_equal(series.read(t).data, blob(t))
    vector = header.replace(b"domain domain domain time", b"domain domain domain RGB-color")
    (tmp_path / "vector.nrrd").write_bytes(vector + four.tobytes())
    colours = open_volume(tmp_path / "vector.nrrd")  # a colour axis is channels, not time
    assert colours.channel_count == 3 and "time_points" not in colours.metadata
    assert len(open_series(tmp_path / "vector.nrrd")) == 1


def test_a_step_of_another_shape_names_its_file(tmp_path):
    paths = raw_series(tmp_path / "run", 3)
    series = open_series(paths[0], dims=DIMS)
    series.read(0)
    paths[2].write_bytes(blob(0)[:8].tobytes())  # a step cut short
    with pytest.raises(VolumeFormatError, match="frame_0003.raw"):
        series.read(2)
    nrrds = tmp_path / "nrrd"
    nrrds.mkdir()
    for t, dims in enumerate((DIMS, DIMS, (12, 20, 16))):
        (nrrds / f"s{t}.nrrd").write_bytes(f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: {' '.join(map(str, dims))}\n"
                                            f"encoding: raw\n\n".encode() + blob(t, dims).tobytes())
    mixed = open_series(nrrds)
    mixed.read(0)
    with pytest.raises(VolumeFormatError, match=r"s2.nrrd.*12x20x16.*s0.nrrd is 24x20x16"):
        mixed.read(2)


def test_a_gap_in_the_numbering_is_a_missing_step(tmp_path):
    """frame_0003 gone: step 2 is still its place (reading it fails naming it), later steps keep theirs."""
    paths = raw_series(tmp_path / "run", 5)
    paths[2].unlink()
    for source in (paths[0], tmp_path / "run", tmp_path / "run" / "frame_*.raw"):
        series = open_series(source, dims=DIMS)
        assert [s.path for s in series.steps] == paths
        with pytest.raises(VolumeFormatError, match="frame_0003.raw.*no such file"):
            series.read(2)
        np.testing.assert_array_equal(series.read(3).data, blob(3))
    raw_series(tmp_path / "tens", 1, name="out_{:d}0.nrrd")  # out_10: numbered in tens, 30 gone
    for n in (20, 40, 50):
        (tmp_path / "tens" / f"out_{n}.nrrd").write_bytes(b"")
    assert [s.path.name for s in open_series(tmp_path / "tens").steps] == ["out_10.nrrd", "out_20.nrrd",
                                                                         "out_30.nrrd", "out_40.nrrd",
                                                                         "out_50.nrrd"]


def test_no_steps_are_reported_by_path(tmp_path):
    with pytest.raises(VolumeFormatError, match="no such file or folder"):
        open_series(tmp_path / "gone")
    with pytest.raises(VolumeFormatError, match="no files match"):
        open_series(tmp_path / "x_*.nrrd")
    with pytest.raises(VolumeFormatError, match="builtin:sphere: a built-in volume is not a time series"):
        open_series("builtin:sphere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(VolumeFormatError, match="empty.*no volume files"):
        open_series(tmp_path / "empty")


def test_the_first_look_pools_a_few_steps():
    """A series whose later steps are brighter: the series' window reaches their values, the
    first step's alone does not."""
    steps = [Volume((blob(3).astype(np.float32) * (1 + k)), name=f"s{k}") for k in range(9)]
    series = _memory_series(steps)
    assert series.look_indices() == [0, 4, 8]
    assert _memory_series(steps[:2]).look_indices() == [0, 1] and _memory_series(steps[:1]).look_indices() == [0]
    look = series.first_look()
    from core.histogram import first_look

    assert look.window[1] > 1.5 * first_look(steps[0]).window[1]
    assert series.look_volume().dims == steps[0].dims


def test_blend_is_linear_in_stored_units():
    a, b = Volume(blob(0)), Volume(blob(2))
    mixed = blend(a, b, 0.25)
    np.testing.assert_allclose(mixed.data, 0.75 * blob(0) + 0.25 * blob(2), atol=1e-4)
    assert blend(a, b, 0.0) is a and blend(a, b, 1.0) is b


# -- the step cache ---------------------------------------------------------------------------
def _memory_series(volumes, delay: float = 0.0, reads: list | None = None):
    """A series whose steps are ``volumes``, read after ``delay`` seconds each (counted in ``reads``)."""
    from pathlib import Path

    from core.series import Step, VolumeSeries

    by_path = {Path(f"/memory/step_{k:04d}.raw"): v for k, v in enumerate(volumes)}

    def reader(path, **_hints):
        time.sleep(delay)
        if reads is not None:
            reads.append(path.name)
        return by_path[path]

    return VolumeSeries([Step(p) for p in by_path], "memory", reader=reader)


def test_the_next_step_is_ready_before_it_is_asked_for():
    reads: list[str] = []
    series = _memory_series([Volume(blob(t)) for t in range(6)], delay=0.1, reads=reads)
    cache = StepCache(series, budget=1 << 20)
    try:
        cache.get(0)
        started = time.monotonic()
        cache.prefetch([1, 2])
        assert time.monotonic() - started < 0.05  # it does not wait for the read
        assert cache.ready(1) is None  # not read yet
        deadline = time.monotonic() + 5
        while cache.ready(2) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert cache.ready(1) is not None and cache.ready(2) is not None
        before = len(reads)
        np.testing.assert_array_equal(cache.get(1).data, blob(1))
        assert len(reads) == before == 3  # step 1 came from the prefetch, not a read at get
    finally:
        cache.close()


def test_a_series_larger_than_the_budget_plays_within_budget_plus_one_step():
    step_bytes = int(np.prod(DIMS))
    series = _memory_series([Volume(blob(t % 7)) for t in range(200)])
    budget = 10 * step_bytes + step_bytes // 2
    cache = StepCache(series, budget=budget)
    assert 200 * step_bytes > 10 * budget
    try:
        playback = Playback(mode="loop")
        for frame in range(1, 201):
            shown = step_at(frame, len(series), playback).first
            np.testing.assert_array_equal(cache.get(shown).data, blob(shown % 7))
            cache.prefetch(step_at(frame + k, len(series), playback).first for k in range(1, 6))
            cache.wait_idle(5.0)
            assert cache.resident_bytes <= budget + step_bytes
            assert shown in cache.held()
        assert 0 < cache.peak_bytes <= budget + step_bytes  # measured over the whole run
        assert cache.reads <= 200 + 5  # each step read about once
    finally:
        cache.close()


def test_a_missing_step_fails_alone_naming_its_file(tmp_path):
    paths = raw_series(tmp_path / "run", 4)
    series = open_series(paths[0], dims=DIMS)
    paths[2].unlink()
    cache = StepCache(series, budget=1 << 20)
    try:
        with pytest.raises(VolumeFormatError, match="frame_0003.raw"):
            cache.get(2)
        np.testing.assert_array_equal(cache.get(3).data, blob(3))
        cache.prefetch([2])
        cache.wait_idle(5.0)
        assert "frame_0003.raw" in str(cache.error(2)) and cache.ready(2) is None
        blob(2).tofile(paths[2])  # back: it is worth reading again, and the next get reads it
        assert cache.error(2) is None
        np.testing.assert_array_equal(cache.get(2).data, blob(2))
        # a held step whose file changes or goes is not handed out as it was
        blob(5).tofile(paths[3])
        np.testing.assert_array_equal(cache.get(3).data, blob(5))
        paths[3].unlink()
        assert cache.ready(3) is None
        with pytest.raises(VolumeFormatError, match="frame_0004.raw"):
            cache.get(3)
    finally:
        cache.close()


def test_opening_a_100_step_series_and_its_first_frame_read_one_step(tmp_path):
    raw_series(tmp_path / "run", 100)
    counted: list[str] = []

    def counting_reader(path, **hints):
        counted.append(path.name)
        return open_volume(path, **hints)

    series = open_series(tmp_path / "run", reader=counting_reader, dims=DIMS)
    assert len(series) == 100 and counted == []
    cache = StepCache(series, budget=1 << 24)
    try:
        cache.get(step_at(1, len(series)).first)
    finally:
        cache.close()
    assert counted == ["frame_0001.raw"]


def test_concurrent_gets_of_one_step_read_it_once():
    reads: list[str] = []
    series = _memory_series([Volume(blob(t)) for t in range(3)], delay=0.1, reads=reads)
    cache = StepCache(series, budget=1 << 20)
    try:
        cache.prefetch([1])
        time.sleep(0.02)
        threads = [threading.Thread(target=cache.get, args=(1,)) for _ in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert reads == ["step_0001.raw"]
    finally:
        cache.close()


# -- the command line -------------------------------------------------------------------------
def _cli(*argv):
    from core.cli import main

    return main([str(a) for a in argv])


def test_info_lists_the_steps(tmp_path, capsys):
    raw_series(tmp_path / "run", 3)
    assert _cli("info", tmp_path / "run" / "frame_0002.raw", "--series", "--dims", *DIMS, "--range", "--json") == 0
    listing = json.loads(capsys.readouterr().out)
    assert listing["count"] == 3
    assert [s["path"].rsplit("/", 1)[-1] for s in listing["steps"]] == [f"frame_{k:04d}.raw" for k in (1, 2, 3)]
    assert listing["steps"][1]["dims"] == list(DIMS) and listing["steps"][1]["dtype"] == "uint8"
    assert listing["steps"][1]["range"] == [float(blob(1).min()), float(blob(1).max())]
    assert _cli("info", tmp_path / "run", "--dims", *DIMS) == 0  # a folder of volumes is a series
    out = capsys.readouterr().out
    assert "a time series of 3 steps" in out and "24 x 20 x 16 uint8" in out


def test_cli_errors_name_the_option_or_the_step_file(tmp_path, capsys):
    paths = raw_series(tmp_path / "run", 3)
    assert _cli("render", "--volume", paths[0], "--dims", *DIMS, "--time", 7, "--out", tmp_path / "x.npy") == 2
    assert "--time 7.0 is out of range: the series has 3 steps" in capsys.readouterr().err
    paths[1].unlink()
    assert _cli("render", "--volume", paths[0], "--dims", *DIMS, "--time", 1, "--out", tmp_path / "x.npy") == 2
    assert "frame_0002.raw: no such file" in capsys.readouterr().err
    assert not (tmp_path / "x.npy").exists()
    # the other steps still render
    assert _cli("render", "--volume", paths[0], "--dims", *DIMS, "--time", 2, "--size", 16, 16, "--samples", 16,
                "--out", tmp_path / "x.npy") == 0


def _render_time(tmp_path, volume_args, time_value, name):
    out = tmp_path / f"{name}.npy"
    code = _cli("render", "--volume", *volume_args, "--time", time_value, "--size", 40, 32,
                "--samples", 64, "--rays", 1, "--shading", "none", "--out", out)
    assert code == 0
    return np.load(out)


def _alone(raycaster, series, volume, size=(40, 32)):
    """The CLI's render of ``volume`` loaded alone: the series' first look, its camera."""
    import dataclasses

    from core.framing import framing_camera
    from core.request import make_request
    from core.settings import RenderSettings

    look_volume = series.look_volume()
    look = series.first_look()
    camera = framing_camera(dataclasses.replace(look_volume, window=look.window), look.transfer_function)
    request = make_request(volume, look.transfer_function, camera, RenderSettings(samples=64, rays=1, shading="none"),
                           window=look.window)
    return raycaster.render_request(request, size)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_render_at_a_time_equals_the_step_loaded_alone(tmp_path, raycaster):
    """For a file series, a 4D NIfTI and an OME-TIFF with T: --time k renders exactly step k,
    opened by itself; a fraction renders the blend of the two steps around it."""
    nib = pytest.importorskip("nibabel")
    tifffile = pytest.importorskip("tifffile")
    paths = raw_series(tmp_path / "run", 4)
    four = np.stack([blob(t) for t in range(4)])
    nib.save(nib.Nifti1Image(four.transpose(3, 2, 1, 0).copy(), np.eye(4)), tmp_path / "four.nii.gz")
    tifffile.imwrite(tmp_path / "four.ome.tif", four, metadata={"axes": "TZYX"})
    cases = {"files": ([paths[0], "--dims", *DIMS], lambda k: open_volume(paths[k], dims=DIMS)),
             "nifti": ([tmp_path / "four.nii.gz"], lambda k: open_volume(tmp_path / "four.nii.gz", time_index=k)),
             "tiff": ([tmp_path / "four.ome.tif"], lambda k: open_volume(tmp_path / "four.ome.tif", time_index=k))}
    for name, (args, alone) in cases.items():
        series = open_series(*args[:1], **({"dims": DIMS} if name == "files" else {}))
        images = []
        for k in (1, 3):
            image = _render_time(tmp_path, args, k, f"{name}{k}")
            expected = _alone(raycaster, series, alone(k))
            assert expected[..., 3].max() > 0.2
            assert _rmse(image, expected) < 1e-6, name
            images.append(image)
        assert _rmse(images[0], images[1]) > 1e-3  # the steps differ
        half = _render_time(tmp_path, args, 1.5, f"{name}-half")
        mixed = _alone(raycaster, series, blend(alone(1), alone(2), 0.5))
        assert _rmse(half, mixed) < 1e-6
        assert _rmse(half, _alone(raycaster, series, alone(1))) > 1e-3


def test_steps_sharing_a_texture_slot_rewrite_one_texture(raycaster):
    """A series' steps take turns in one GPU texture (rewritten in place), and each renders as
    it does with a texture of its own."""
    import dataclasses

    from core import Camera, TransferFunction
    from core.histogram import first_look
    from core.settings import RenderSettings

    steps = [Volume(blob(t), name=f"s{t}") for t in range(3)]
    slot = object()
    shared = [dataclasses.replace(v, texture_slot=slot) for v in steps]
    tf: TransferFunction = first_look(steps[0]).transfer_function
    camera = Camera.perspective(eye=(2.0, -1.5, 1.2), target=steps[0].extent / 2, up=(0, 0, 1), fov_y=35)
    settings = RenderSettings(samples=64, rays=1, shading="none")
    alone = [raycaster.render(v, tf, camera, (32, 24), settings) for v in steps]
    rewrites = raycaster.stats["texture_rewrites"]
    for k in (0, 1, 2, 1):
        image = raycaster.render(shared[k], tf, camera, (32, 24), settings)
        np.testing.assert_array_equal(image, alone[k])
    assert raycaster.stats["texture_rewrites"] - rewrites == 3  # the first upload made it
    assert _rmse(alone[0], alone[2]) > 1e-3
