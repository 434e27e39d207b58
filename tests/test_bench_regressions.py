"""Each failure the stability sweeps found (docs/BENCHMARKS.md, section 3), pinned by the error
bound the docs state for it. The scenes and bounds live in core/bench/failures.py, so the bench
measures exactly what these tests assert; here each bound is spelled out once more, so that a
change of the bounds shows in this file's diff too."""

from __future__ import annotations

import pytest

from core.bench import failures
from core.bench.quantized import Table8Raycaster


@pytest.fixture(scope="module")
def table8(raycaster):
    rc = Table8Raycaster(raycaster.ctx)
    yield rc
    rc.release()


def measure(key: str, gl, table8=None) -> dict[str, float]:
    return failures.measure(failures.BY_KEY[key], gl, table8)


def bound(key: str, metric: str) -> float:
    return next(v for m, _, v in failures.BY_KEY[key].bounds if m == metric)


def test_post_slab_artefacts(gl):
    """A peak of half-width 1/128 at 300 samples: post-classification steps over the shell in
    bands (slab artefacts), pre-integration integrates it exactly between samples."""
    v = measure("post-slab", gl)
    assert v["post"] > bound("post-slab", "post") == 0.008
    assert v["preint"] < bound("post-slab", "preint") == 0.004
    assert v["post/preint"] > bound("post-slab", "post/preint") == 4.0


def test_table_resolution_limit(gl):
    """A peak narrower than the spacing of a 256-entry table falls between its nodes: every
    method loses it; a 1024-entry table (1024^2 pre-integration) keeps it."""
    v = measure("table-limit", gl)
    assert v["preint 256"] > bound("table-limit", "preint 256") == 0.015
    assert v["preint 1024"] < bound("table-limit", "preint 1024") == 0.006


def test_preint_approx_high_extinction(gl):
    """preint-approx neglects attenuation inside a segment: at opacity 0.999 per unit, with the
    colour changing inside segments of ~1 voxel, it departs from the full table."""
    v = measure("approx-extinction", gl)
    assert v["preint-approx-preint"] > bound("approx-extinction", "preint-approx-preint") == 0.005
    assert v["preint"] < bound("approx-extinction", "preint") == 0.003


def test_table8_low_extinction(gl, table8):
    """An 8-bit table rounds per-step opacities below 1/510 to zero: a faint TF vanishes."""
    v = measure("table8-low-extinction", gl, table8)
    assert v["8-bit"] > bound("table8-low-extinction", "8-bit") == 0.02
    assert v["8-bit/float"] > bound("table8-low-extinction", "8-bit/float") == 100.0


def test_table8_small_steps(gl, table8):
    """The same rounding at very small steps (16384 samples per pixel), where the float table
    is as good as ever."""
    v = measure("table8-small-steps", gl, table8)
    assert v["8-bit"] > bound("table8-small-steps", "8-bit") == 0.008
    assert v["float"] < bound("table8-small-steps", "float") == 0.002


def test_taylor_large_steps(gl):
    """alpha = tau d overestimates opacity once tau d is not small (64 samples on a shell)."""
    v = measure("taylor-large-steps", gl)
    assert v["preint+taylor"] > bound("taylor-large-steps", "preint+taylor") == 0.009
    assert v["preint"] < bound("taylor-large-steps", "preint") == 0.002


def test_very_large_steps(gl):
    """At 8 samples per pixel (segments of ~14 voxels) s is no longer linear within a segment:
    pre-integration fails too, post-classification much worse."""
    v = measure("few-samples", gl)
    assert v["post"] > bound("few-samples", "post") == 0.07
    assert v["preint"] > bound("few-samples", "preint") == 0.009
    assert v["post/preint"] > bound("few-samples", "post/preint") == 3.0


def test_holds_needs_every_bound_strictly():
    """failures.holds is the report's "holds" column: each bound is strict, and one value on
    the wrong side of any one bound fails the case (no GL: values made up around the bounds)."""
    for case in failures.CASES:
        beyond = {m: v * 2 if op == ">" else v / 2 for m, op, v in case.bounds}
        assert failures.holds(case, beyond), case.key
        for metric, op, v in case.bounds:
            assert not failures.holds(case, {**beyond, metric: v}), (case.key, metric)  # on the bound
            wrong = v / 2 if op == ">" else v * 2
            assert not failures.holds(case, {**beyond, metric: wrong}), (case.key, metric)


def test_catalogue_names_a_test_for_every_case():
    names = {name for name in globals() if name.startswith("test_")}
    assert {c.test for c in failures.CASES} <= names
