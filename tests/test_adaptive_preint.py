"""Adaptive pre-integration (core.preintegration.sharp_cells, addon/shaders/adaptive.glsl): a
segment whose value range meets a sharp part of the transfer function is split at its midpoint
into two half steps. Its float64 model (core.reference.render_segments(adaptive=True)) is
measured against the converged reference, the GPU against the model; the split is counted
(COUNT_WORK: each split fetches one midpoint more) and the frames where it does not apply are
the frames without it. On split segments the change the split makes is a per-pixel error
indicator (Raycaster.render_split_error, the CLI's --error-out)."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import SIZE, perspective_oblique, reference, rmse, scene, settings, sphere

from core import ControlPoint, SettingsError, TransferFunction
from core.bench.instrumentation import FETCHES, SEGMENTS, work_counts
from core.cli import main
from core.cuts import ClipPlane, CutBox, Cuts
from core.gpu.tables import SPLIT_ITERATIONS, adaptive_preint
from core.lighting import Shading
from core.preintegration import SHARP_MARGIN_CELLS, meets_sharp, sharp_cells, sharp_prefix
from core.reference import render_segments
from core.request import make_request
from core.settings import RenderSettings

SHARP, SMOOTH = "sphere-sharp-ortho", "ml-smooth-perspective"
# the float32 noise of a GPU frame against its float64 model: the tables' rounding and their
# bilinear reads (the linear frames of these scenes are 1.3e-5 from their model)
MODEL_NOISE = 5e-5


def tau_table(points: list[tuple[float, float]], size: int = 65) -> np.ndarray:
    s = np.linspace(0.0, 1.0, size)
    tau = np.interp(s, [p[0] for p in points], [p[1] for p in points])
    return np.column_stack([np.ones((size, 3)), tau])


# -- the sharp cells and the range test --------------------------------------------------------
def test_a_flat_tf_has_no_sharp_cell_and_a_peak_its_flanks():
    assert not sharp_cells(tau_table([(0.0, 3.0), (1.0, 3.0)]), 0.01).any()
    sharp = sharp_cells(tau_table([(0.0, 0.0), (0.5, 0.0), (0.5625, 40.0), (0.625, 0.0), (1.0, 0.0)]), 0.01)
    cells = np.flatnonzero(sharp)
    assert cells.min() >= 32 and cells.max() <= 39  # the peak's cells between s = 0.5 and 0.625
    assert not sharp[:32].any() and not sharp[40:].any()


def test_the_range_test_counts_cells_with_their_margin():
    sharp = np.zeros(64, dtype=bool)
    sharp[40] = True  # s in [40/64, 41/64)
    prefix = sharp_prefix(sharp)
    near = 40.0 / 64 - 0.5 * SHARP_MARGIN_CELLS / 64  # within the margin below the cell
    far = 40.0 / 64 - 2.0 * SHARP_MARGIN_CELLS / 64
    assert meets_sharp(prefix, np.array([0.1, 0.64, near, far]), np.array([0.9, 0.64, near, far])).tolist() == \
        [True, True, True, False]


# -- the float64 model -------------------------------------------------------------------------
def test_the_model_at_128_samples_has_at_most_half_the_linear_models_error_on_a_sharp_tf():
    volume, tf, camera = scene(SHARP)
    converged = reference(SHARP)
    linear = rmse(render_segments(volume, tf, camera, SIZE, 128, adaptive=False), converged)
    adaptive = rmse(render_segments(volume, tf, camera, SIZE, 128, adaptive=True), converged)
    assert adaptive <= 0.5 * linear, (adaptive, linear)


def test_the_model_splits_only_preint():
    volume, tf, camera = scene(SMOOTH)
    for on in (False, True):
        np.testing.assert_array_equal(render_segments(volume, tf, camera, (8, 8), 16, "post", adaptive=on),
                                      render_segments(volume, tf, camera, (8, 8), 16, "post", adaptive=False))
    assert not np.array_equal(render_segments(volume, tf, camera, (8, 8), 16, adaptive=True),
                              render_segments(volume, tf, camera, (8, 8), 16, adaptive=False))


# -- the GPU against the model -----------------------------------------------------------------
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
@pytest.mark.parametrize("name", [SMOOTH, SHARP])
def test_the_gpu_matches_its_float64_model(gl, name, compositing):
    volume, tf, camera = scene(name)
    table = 1024  # the sharp shell's narrow peak needs the fine table for the model to show
    frame = {on: gl.render(volume, tf, camera, SIZE, settings(samples=32, table_size=table, compositing=compositing,
                                                               adaptive_preint=on)) for on in (False, True)}
    model = {on: render_segments(volume, tf, camera, SIZE, 32, adaptive=on, table_size=table) for on in (False, True)}
    noise = rmse(frame[False], model[False])
    assert rmse(frame[True], model[True]) <= max(1.5 * noise, MODEL_NOISE), (noise, rmse(frame[True], model[True]))
    assert rmse(frame[True], frame[False]) > 20 * max(noise, MODEL_NOISE)  # the split shows


def test_with_cuts_each_interval_start_splits_as_the_model(gl):
    """The partial segments at the intervals' starts and ends (a clip plane; a cutaway: two
    intervals a ray) split as the model's."""
    volume, tf, camera = scene(SMOOTH)
    for cuts in (Cuts(planes=(ClipPlane((0.5, 0.5, 0.5), (0.3, 0.5, 0.8)),)),
                 Cuts(cutaways=(CutBox.from_corners((0.3, 0.3, 0.3), (0.7, 0.7, 0.7)),))):
        frame = {on: gl.render(volume, tf, camera, SIZE, settings(samples=32, adaptive_preint=on), cuts=cuts)
                 for on in (False, True)}
        model = {on: render_segments(volume, tf, camera, SIZE, 32, adaptive=on, cuts=cuts) for on in (False, True)}
        noise = rmse(frame[False], model[False])
        assert rmse(frame[True], model[True]) <= max(1.5 * noise, MODEL_NOISE)
        assert rmse(frame[True], frame[False]) > 20 * max(noise, MODEL_NOISE)


@pytest.mark.parametrize("filter", ["linear", "cubic"])
def test_lit_pieces_match_the_model(gl, filter):
    """Lit, each half is lit on its own: trilinear by its segment's two ends (the midpoint keeps
    no gradient), tricubic at its own midpoint; the model lights its halves alike."""
    volume, tf, camera = scene(SMOOTH)
    shading = Shading(model="phong")
    frame = {on: gl.render(volume, tf, camera, SIZE, settings(samples=32, shading="phong", filter=filter,
                                                               adaptive_preint=on), shading=shading)
             for on in (False, True)}
    model = {on: render_segments(volume, tf, camera, SIZE, 32, "preint", shading, filter=filter, adaptive=on)
             for on in (False, True)}
    noise = rmse(frame[False], model[False])
    assert rmse(frame[True], model[True]) <= max(1.5 * noise, MODEL_NOISE), (noise, rmse(frame[True], model[True]))
    assert rmse(frame[True], frame[False]) > 20 * max(noise, MODEL_NOISE)


# -- where it applies, and what it costs -------------------------------------------------------
def test_it_applies_to_one_channels_preint_integrated_in_either_order():
    on = RenderSettings(adaptive_preint=True)
    assert adaptive_preint(on) and adaptive_preint(on.replace(compositing="btf"))
    for other in ({"compositing": "mip"}, {"compositing": "iso"}, {"classification": "post"},
                  {"classification": "preint-approx"}, {"adaptive_preint": False}):
        assert not adaptive_preint(on.replace(**other)), other


def test_its_tables_are_built_once_per_classification(gl):
    volume, tf, camera = scene(SMOOTH)
    on = settings(samples=40, adaptive_preint=True)

    def builds():
        return gl.stats["half_preint_builds"], gl.stats["sharp_builds"]

    gl.render(volume, tf, camera, (8, 8), on)
    start = builds()
    gl.render(volume, tf, camera, (12, 8), on)
    assert builds() == start
    gl.render(volume, tf, camera, (8, 8), on.replace(samples=80))  # a new step: new tables
    assert builds() == (start[0] + 1, start[1] + 1)


def test_where_it_does_not_apply_the_frame_is_the_frame_without_it(gl):
    volume, tf, camera = scene(SMOOTH)
    for kw in ({"compositing": "mip"}, {"classification": "post"}, {"classification": "preint-approx"}):
        frames = [gl.render(volume, tf, camera, SIZE, settings(samples=32, adaptive_preint=on, **kw))
                  for on in (False, True)]
        np.testing.assert_array_equal(frames[0], frames[1])


def test_the_split_is_counted_and_happens_on_a_small_share_of_segments(gl):
    """A shell of one TF peak over a smooth field: only segments whose values reach the peak
    split; each takes SPLIT_ITERATIONS loop iterations more, a fetch and a piece classified each."""
    volume, camera = sphere(), perspective_oblique()
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.3, 0.8), 0.05), ControlPoint(0.55, (0.2, 0.3, 0.8), 0.05),
                           ControlPoint(0.6, (1.0, 0.6, 0.2), 0.9), ControlPoint(0.65, (0.2, 0.3, 0.8), 0.05),
                           ControlPoint(1.0, (0.2, 0.3, 0.8), 0.05)], name="haze+shell")
    counts = {}
    for on in (False, True):
        request = make_request(volume, tf, camera, settings(samples=128, adaptive_preint=on))
        counts[on] = work_counts(gl, request, SIZE).sum(axis=(0, 1))
    splits = (counts[True][FETCHES] - counts[False][FETCHES]) / SPLIT_ITERATIONS
    assert counts[True][SEGMENTS] - counts[False][SEGMENTS] == SPLIT_ITERATIONS * splits
    share = splits / counts[False][SEGMENTS]
    assert 0.0 < share < 0.25, share


# -- the per-pixel error indicator -------------------------------------------------------------
def test_the_error_indicator_tracks_the_true_error_and_leaves_the_image_alone(gl):
    volume, tf, camera = scene(SHARP)
    request = make_request(volume, tf, camera, settings(samples=32, adaptive_preint=True))
    image, indicator = gl.render_split_error(request, SIZE)
    np.testing.assert_array_equal(image, gl.render_request(request, SIZE))
    assert indicator.shape == image.shape[:2] and (indicator >= 0.0).all()
    assert (indicator[image[..., 3] == 0.0] == 0.0).all()  # nothing split where nothing shows
    error = np.abs(image - reference(SHARP)).max(axis=-1)
    assert np.corrcoef(indicator.ravel(), error.ravel())[0, 1] > 0.5


def test_the_error_indicator_needs_the_split(gl):
    volume, tf, camera = scene(SHARP)
    for kw in ({"adaptive_preint": False}, {"classification": "post"}, {"compositing": "mip"}):
        with pytest.raises(SettingsError, match="adaptive pre-integration"):
            gl.render_split_error(make_request(volume, tf, camera, settings(samples=32, **{"adaptive_preint": True,
                                                                                           **kw})), SIZE)


def test_the_cli_writes_the_indicator_and_refuses_a_bad_path(tmp_path):
    base = ["render", "--size", "12", "12", "--samples", "32", "--adaptive-preint", "--out", str(tmp_path / "image.npy")]
    assert main([*base, "--error-out", str(tmp_path / "error.npy")]) == 0
    indicator = np.load(tmp_path / "error.npy")
    assert indicator.shape == (12, 12) and indicator.max() > 0.0
    assert main([*base, "--error-out", str(tmp_path / "missing" / "error.npy")]) == 2
    assert main([*base, "--error-out", str(tmp_path / "error.txt")]) == 2
    assert main([*base, "--classification", "post", "--error-out", str(tmp_path / "post.npy")]) == 2
    assert main([*base, "--no-adaptive-preint", "--error-out", str(tmp_path / "off.npy")]) == 2
    assert not (tmp_path / "post.npy").exists()
