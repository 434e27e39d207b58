"""Adaptive steps (core.occupancy.step_multipliers, raycast.glsl's long segments): bricks on a flat
part of the transfer function take segments of several base steps, classified once. The work
removed is counted by the bench's COUNT_WORK build (segments classified); the images stay within
float rounding of the unit-step images and as close to the float64 reference."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenes import rmse, settings, sharp_tf

from core import Camera, ControlPoint, RenderSettings, TransferFunction
from core.bench.instrumentation import FETCHES, SEGMENTS, work_counts
from core.builtin import builtin_volume
from core.cli import build_parser, settings_from_arguments
from core.lighting import Shading
from core.occupancy import FLAT_TOLERANCE, MAX_MULTIPLIER, step_multipliers
from core.reference import render_reference
from core.request import make_request
from core.transfer import peak

SIZE = (32, 32)
WINDOW = (0.0, 1.0)
TABLE = 64
HAZE = (0.4, 0.6, 0.9)


def table(points: list[tuple[float, float]], size: int = TABLE) -> np.ndarray:
    """A (size, 4) classified table: rgb = HAZE, tau linear between (s, tau) points."""
    s = np.linspace(0.0, 1.0, size)
    tau = np.interp(s, [p[0] for p in points], [p[1] for p in points])
    return np.column_stack([np.tile(HAZE, (size, 1)), tau])


def ranges(s_lo: float, s_hi: float, shape=(3, 3, 3)) -> tuple[np.ndarray, np.ndarray]:
    return np.full(shape, s_lo), np.full(shape, s_hi)


# -- core.occupancy --------------------------------------------------------------------------
def test_a_flat_range_takes_the_longest_multiplier():
    lo, hi = ranges(0.3, 0.5)
    flat = table([(0.0, 0.0), (0.2, 0.0), (0.25, 2.0), (0.7, 2.0), (0.75, 0.0), (1.0, 0.0)])
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, flat, TABLE), MAX_MULTIPLIER)


def test_a_tf_edge_inside_the_range_takes_base_steps():
    lo, hi = ranges(0.3, 0.5)
    edge = table([(0.0, 2.0), (0.4, 2.0), (0.45, 5.0), (1.0, 5.0)])
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, edge, TABLE), 1)
    # the same for emission alone: tau flat, L steps
    colour = table([(0.0, 2.0), (1.0, 2.0)])
    colour[TABLE // 2:, 0] = 1.0
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, colour, TABLE), 1)


def test_flat_means_within_the_tolerance():
    lo, hi = ranges(0.3, 0.5)
    for change, expected in ((0.5 * FLAT_TOLERANCE, MAX_MULTIPLIER), (2.0 * FLAT_TOLERANCE, 1)):
        nearly = table([(0.0, 2.0), (0.4, 2.0), (0.41, 2.0 * (1 + change)), (1.0, 2.0 * (1 + change))])
        np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, nearly, TABLE), expected)


def test_empty_bricks_are_unaffected():
    """Zero extinction is flat too, but those bricks are skipped, not marched: 1."""
    lo, hi = ranges(0.3, 0.5)
    empty = table([(0.0, 0.0), (0.8, 0.0), (1.0, 3.0)])
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, empty, TABLE), 1)


def test_a_neighbour_across_an_edge_takes_the_brick_out():
    """Long segments end in a brick's neighbourhood: its range must be flat as well."""
    lo, hi = ranges(0.3, 0.5, shape=(1, 1, 5))
    hi[0, 0, 4] = 0.9  # the last brick reaches past the plateau
    flat = table([(0.0, 2.0), (0.6, 2.0), (0.7, 6.0), (1.0, 6.0)])
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, flat, TABLE)[0, 0],
                                  [MAX_MULTIPLIER, MAX_MULTIPLIER, MAX_MULTIPLIER, 1, 1])


def test_the_range_is_widened_to_the_table_nodes_around_it():
    """A range ending between two nodes reads both: an edge at the next node counts."""
    node = 1.0 / (TABLE - 1)
    lo, hi = ranges(0.3, 20.5 * node)
    edge = table([(0.0, 2.0), (21 * node, 2.0), (22 * node, 4.0), (1.0, 4.0)])
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, edge, TABLE), MAX_MULTIPLIER)
    lo, hi = ranges(0.3, 21.5 * node)
    np.testing.assert_array_equal(step_multipliers(lo, hi, WINDOW, edge, TABLE), 1)


# -- the GPU ---------------------------------------------------------------------------------
@cache
def smooth_volume():
    return builtin_volume("sphere", dims=(96, 96, 96))


def camera() -> Camera:
    return Camera.perspective((1.9, -1.2, 1.5), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), 35.0)


def haze_tf() -> TransferFunction:
    """A flat haze over most of the sphere's values, a sharp shell near its centre."""
    return TransferFunction([ControlPoint(0.0, HAZE, 0.05), ControlPoint(0.6, HAZE, 0.05),
                             *peak(0.85, 0.05, (1.0, 0.6, 0.2), 0.8), ControlPoint(1.0, (0, 0, 0), 0.0)],
                            name="haze")


@cache
def haze_reference() -> np.ndarray:
    return render_reference(smooth_volume(), haze_tf(), camera(), SIZE)


def on_and_off(gl, tf, s, shading=None):
    """(images, work counts), each {adaptive_steps: result}."""
    volume, cam = smooth_volume(), camera()
    images = {a: gl.render(volume, tf, cam, SIZE, s.replace(adaptive_steps=a), shading=shading) for a in (False, True)}
    counts = {a: work_counts(gl, make_request(volume, tf, cam, s.replace(adaptive_steps=a), shading=shading), SIZE)
              for a in (False, True)}
    return images, counts


@pytest.mark.parametrize("compositing", ["ftb", "btf"])
@pytest.mark.parametrize("samples", [256, 1024])
def test_a_flat_haze_classifies_fewer_segments_and_keeps_the_image(gl, compositing, samples):
    s = settings(samples=samples, compositing=compositing)
    images, counts = on_and_off(gl, haze_tf(), s)
    off, on = counts[False], counts[True]
    assert on[..., SEGMENTS].sum() < 0.5 * off[..., SEGMENTS].sum()
    assert on[..., FETCHES].sum() < 0.5 * off[..., FETCHES].sum()
    assert (on[..., SEGMENTS] <= off[..., SEGMENTS]).all()
    # the long segments are the unit steps composited: float rounding apart, the same image
    assert np.abs(images[True] - images[False]).max() < 1e-4
    ref = haze_reference()
    assert rmse(images[True], ref) < 5e-4
    assert rmse(images[True], ref) < rmse(images[False], ref) + 1e-5


@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_jittered_rays_coherence_and_early_termination_keep_their_bounds(gl, compositing):
    """With the renderer's own rays (4 jittered, coherence, termination 0.99) a long segment
    may end past where unit steps would stop: at most the termination's own error apart."""
    s = RenderSettings(shading="none", compositing=compositing, samples=1024)
    images, counts = on_and_off(gl, haze_tf(), s)
    assert counts[True][..., SEGMENTS].sum() < 0.5 * counts[False][..., SEGMENTS].sum()
    assert np.abs(images[True] - images[False]).max() <= 1.0 - s.termination + 1e-4


@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_a_sharp_tf_everywhere_changes_nothing(gl, compositing):
    s = settings(samples=256, compositing=compositing)
    images, counts = on_and_off(gl, sharp_tf(), s)
    assert images[True][..., 3].max() > 0.3  # the shell is in view
    np.testing.assert_array_equal(counts[True], counts[False])
    np.testing.assert_array_equal(images[True], images[False])


@pytest.mark.parametrize("classification", ["post", "preint-approx"])
def test_other_classifications_keep_unit_steps(gl, classification):
    images, counts = on_and_off(gl, haze_tf(), settings(samples=256, classification=classification))
    np.testing.assert_array_equal(counts[True], counts[False])
    np.testing.assert_array_equal(images[True], images[False])


def test_lit_long_segments_are_at_most_a_voxel(gl):
    """Lit segments are lit by their two ends: coarse steps (over half a voxel, where two would
    exceed one) stay unit steps, fine ones grow to a voxel and keep the lit image (within 2e-4,
    under the 5e-4 tests/test_gpu_lighting.py allows a lit frame against render_segments)."""
    shading = Shading(model="phong")
    coarse_images, coarse = on_and_off(gl, haze_tf(), settings(samples=256), shading)
    np.testing.assert_array_equal(coarse[True], coarse[False])
    np.testing.assert_array_equal(coarse_images[True], coarse_images[False])
    images, counts = on_and_off(gl, haze_tf(), settings(samples=1024), shading)
    assert counts[True][..., SEGMENTS].sum() < 0.5 * counts[False][..., SEGMENTS].sum()
    assert rmse(images[True], images[False]) < 2e-4


def test_off_without_empty_skipping(gl):
    """Adaptive steps ride on the brick walk of empty skipping."""
    s = settings(samples=256, empty_skipping=False)
    images, counts = on_and_off(gl, haze_tf(), s)
    np.testing.assert_array_equal(counts[True], counts[False])


# -- the setting -----------------------------------------------------------------------------
def test_the_flag_round_trips_through_the_cli():
    parse = build_parser().parse_args
    assert settings_from_arguments(parse(["render", "--no-adaptive-steps"])).adaptive_steps is False
    assert settings_from_arguments(parse(["render", "--adaptive-steps"])).adaptive_steps is True
    with pytest.raises(SystemExit) as exit_:
        parse(["render", "--adaptive-steps=sometimes"])
    assert exit_.value.code == 2
