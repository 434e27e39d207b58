"""Cuts on the GPU against the float64 reference with the same cuts (core/reference.py): exact
at the cut (a tilted clip plane through Bucky with a sharp transfer function is as accurate as
the uncut volume, pre-integration keeps its lead), every compositing mode, caps and cut-face
lighting, the work a crop saves, and the CLI's cut options."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scenes import perspective_oblique, rmse, settings, sharp_tf, smooth_tf, sphere

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bench.cuts import PLANE_NORMAL
from core.bench.cuts import sharp_tf as bucky_sharp_shell
from core.bench.datasets import BY_KEY, load
from core.bench.instrumentation import FETCHES, work_counts
from core.cli import main
from core.cuts import ClipPlane, CutBox, Cuts
from core.gpu.gl import write_uniform
from core.gpu.variants import variant_defines
from core.lighting import Shading
from core.reference import box_intersection, render_isosurface, render_reference, render_segments
from core.request import make_request
from core.shaders import SHIPPED

SIZE = (40, 40)
CENTRE = (0.5, 0.5, 0.5)


def tilted_plane(cap: str = "none") -> Cuts:
    return Cuts(planes=(ClipPlane(CENTRE, PLANE_NORMAL, cap),))


def central_cutaway(cap: str = "none") -> Cuts:
    return Cuts(cutaways=(CutBox.from_corners((0.3, 0.3, 0.3), (0.7, 0.7, 0.7), cap),))


def octant_cutaway(cap: str = "none") -> Cuts:
    return Cuts(cutaways=(CutBox.from_corners(CENTRE, (1.0, 1.0, 1.0), cap),))


@cache
def bucky():
    dataset, why = load(BY_KEY["bucky"])
    if dataset is None:
        pytest.skip(f"Bucky is not here: {why}")
    return dataset


@cache
def bucky_reference(cut: bool) -> np.ndarray:
    dataset = bucky()
    return render_reference(dataset.volume, bucky_sharp_shell(), dataset.camera, (48, 48),
                            cuts=tilted_plane() if cut else None)


def test_a_tilted_clip_plane_through_bucky_is_as_accurate_as_the_uncut_volume(gl):
    dataset = bucky()
    samples = 256
    error = {}
    for classification in ("post", "preint"):
        for cut in (False, True):
            request = make_request(dataset.volume, bucky_sharp_shell(), dataset.camera,
                                   settings(classification=classification, samples=samples),
                                   cuts=tilted_plane() if cut else None)
            error[classification, cut] = rmse(gl.render_request(request, (48, 48)), bucky_reference(cut))
    assert np.abs(bucky_reference(True) - bucky_reference(False)).max() > 0.3  # the cut shows
    for classification in ("post", "preint"):
        assert error[classification, True] <= 1.2 * error[classification, False], error
    assert error["preint", False] * 3.0 <= error["post", False], error  # as it is uncut ...
    assert error["preint", True] * 3.0 <= error["post", True], error  # ... and cut


def pixel_intervals(cuts: Cuts, camera: Camera, extent, size):
    origin, direction = camera.pixel_rays(*size)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    t0, t1 = box_intersection(origin, direction, np.asarray(extent))
    return cuts.kept(origin, direction, t0, np.maximum(t1, t0))


def test_the_kept_lengths_of_random_cuts_are_exact_on_the_gpu(gl):
    """A uniform medium's opacity is 1 - exp(-tau L) for the kept length L whatever the step:
    the GPU's intervals (cuts.glsl) against Cuts.kept, for planes, tilted crops and cutaways."""
    volume = Volume(np.full((8, 8, 8), 200, np.uint8))
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.9), ControlPoint(1.0, (1, 1, 1), 0.9)], unit=1.0)
    camera = perspective_oblique()
    rng = np.random.default_rng(11)
    for _ in range(4):
        tilt = rng.uniform(-0.2, 0.2, (3, 3))
        cuts = Cuts(planes=(ClipPlane(tuple(rng.uniform(0.3, 0.7, 3)), tuple(rng.normal(size=3))),),
                    crops=(CutBox(tuple(rng.uniform(0.4, 0.6, 3)), tuple(map(tuple, np.eye(3) * 0.4 + tilt))),),
                    cutaways=tuple(CutBox(tuple(rng.uniform(0.3, 0.7, 3)), tuple(map(tuple, np.eye(3) * 0.15 + tilt)))
                                   for _ in range(2)))
        image = gl.render(volume, tf, camera, SIZE, settings(classification="post", samples=64), cuts=cuts)
        kept = pixel_intervals(cuts, camera, volume.extent, SIZE)
        length = np.clip(kept.spans[..., 1] - kept.spans[..., 0], 0.0, None).sum(axis=-1)
        expected = -np.expm1(length * np.log1p(-0.9)).reshape(SIZE[1], SIZE[0])
        assert expected.max() > 0.3 and expected.min() == 0.0  # the cuts keep some of the box, not all
        np.testing.assert_allclose(image[..., 3], expected, atol=2e-4)


@pytest.mark.parametrize("classification", ["post", "preint"])
def test_a_central_cutaway_leaves_two_intervals_and_matches_the_reference(gl, classification):
    volume, tf, camera = sphere(), sharp_tf(), perspective_oblique()
    cuts = central_cutaway()
    kept = pixel_intervals(cuts, camera, volume.extent, SIZE)
    two = (~kept.empty).sum(axis=-1) == 2
    assert two.reshape(SIZE[1], SIZE[0])[SIZE[1] // 2, SIZE[0] // 2]  # the rays through the centre
    assert two.sum() > 100
    reference = render_reference(volume, tf, camera, SIZE, cuts=cuts)
    uncut_reference = render_reference(volume, tf, camera, SIZE)
    error = {}
    for name, cut, wanted in (("cut", cuts, reference), ("uncut", None, uncut_reference)):
        image = gl.render(volume, tf, camera, SIZE, settings(classification=classification, samples=128), cuts=cut)
        error[name] = rmse(image, wanted)
    assert rmse(reference, uncut_reference) > 5 * error["cut"]  # the cutaway shows
    if classification == "preint":
        assert error["cut"] <= 1.2 * error["uncut"], error
    # the shader's own discretisation in float64 (post's front-sample bias, which the shell's
    # far side no longer offsets behind the cutaway, included) agrees closer still
    segments = render_segments(volume, tf, camera, SIZE, 128, classification, cuts=cuts)
    assert rmse(gl.render(volume, tf, camera, SIZE, settings(classification=classification, samples=128),
                          cuts=cuts), segments) < 3e-3


@pytest.mark.parametrize("compositing", ["btf", "mip"])
def test_btf_and_mip_with_cuts_match_the_reference(gl, compositing):
    volume, tf, camera = sphere(), smooth_tf(), perspective_oblique()
    for cuts in (tilted_plane(), octant_cutaway()):
        reference = render_reference(volume, tf, camera, SIZE, compositing=compositing, cuts=cuts)
        uncut = render_reference(volume, tf, camera, SIZE, compositing=compositing)
        image = gl.render(volume, tf, camera, SIZE, settings(compositing=compositing, samples=256), cuts=cuts)
        error = rmse(image, reference)
        assert error < 3e-3, (compositing, cuts)
        assert rmse(uncut, reference) > 5 * error  # the cut shows


@pytest.mark.parametrize("cut_shading", [True, False])
def test_iso_surfaces_with_cuts_match_the_reference(gl, cut_shading):
    volume, camera = sphere(), perspective_oblique()
    shading = Shading(model="phong")
    for cuts in (tilted_plane(), octant_cutaway()):
        request = make_request(volume, None, camera, settings(compositing="iso", iso=0.5, cut_shading=cut_shading),
                               shading=shading, cuts=cuts)
        image, depth = gl.render_isosurface(request, SIZE)
        wanted, wanted_depth = render_isosurface(volume, camera, SIZE, 0.5, shading=shading, cuts=cuts,
                                                 cut_shading=cut_shading)
        uncut, _ = render_isosurface(volume, camera, SIZE, 0.5, shading=shading)
        assert rmse(uncut, wanted) > 0.02
        assert rmse(image, wanted) < 2e-3
        assert np.array_equal(np.isfinite(depth), np.isfinite(wanted_depth))
        hit = np.isfinite(depth)
        np.testing.assert_allclose(depth[hit], wanted_depth[hit], atol=1e-3)


def test_cut_faces_are_lit_by_their_normal_switchably(gl):
    """Behind a cut through dense material the face's normal lights the first voxel: the GPU
    agrees with the shader's discretisation in float64 either way, and the switch matters."""
    volume, tf, camera = sphere(), smooth_tf(), perspective_oblique()
    shading = Shading(model="phong")
    images = {}
    for cut_shading in (True, False):
        for classification in ("post", "preint"):
            request = make_request(volume, tf, camera, settings(classification=classification, samples=256,
                                                                shading="phong", cut_shading=cut_shading),
                                   shading=shading, cuts=tilted_plane())
            image = gl.render_request(request, SIZE)
            wanted = render_segments(volume, tf, camera, SIZE, 256, classification, shading=shading,
                                     cuts=tilted_plane(), cut_shading=cut_shading)
            assert rmse(image, wanted) < 1e-3, (cut_shading, classification)
            images[cut_shading, classification] = image
    assert rmse(images[True, "post"], images[False, "post"]) > 5e-3
    # the float64 discretisation converges to the reference's lit face
    reference = render_reference(volume, tf, camera, SIZE, shading=shading, cuts=tilted_plane())
    assert rmse(images[True, "preint"], reference) < 2e-3


@pytest.mark.parametrize("cap, lit, compositing", [("tf", False, "ftb"), ("grey", False, "ftb"), ("tf", True, "ftb"),
                                                    ("grey", True, "ftb"), ("tf", True, "btf")])
def test_caps_match_the_reference(gl, cap, lit, compositing):
    volume, tf, camera = sphere(), smooth_tf(), perspective_oblique()
    shading = Shading(model="phong") if lit else None
    cuts = octant_cutaway(cap)
    request = make_request(volume, tf, camera, settings(samples=256, shading="phong" if lit else "none",
                                                        compositing=compositing), shading=shading, cuts=cuts)
    image = gl.render_request(request, SIZE)
    wanted = render_reference(volume, tf, camera, SIZE, shading=shading, cuts=cuts)
    hollow = render_reference(volume, tf, camera, SIZE, shading=shading, cuts=octant_cutaway())
    assert rmse(hollow, wanted) > 0.02  # the cap shows
    assert rmse(image, wanted) < 3e-3
    opaque = wanted[..., 3] > 1.0 - 1e-9
    assert opaque.sum() > 20 and np.all(image[opaque, 3] > 0.999)


def test_a_tf_cap_leaves_clear_air_clear(gl):
    """Where the TF is clear at the face's value the ray goes on as if the face were uncapped."""
    volume, camera = sphere(), perspective_oblique()
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.4, 1.0), 0.0), ControlPoint(0.6, (0.2, 0.4, 1.0), 0.0),
                           ControlPoint(0.7, (1.0, 0.8, 0.3), 0.9), ControlPoint(1.0, (1.0, 0.8, 0.3), 0.9)])
    far_corner = Cuts(cutaways=(CutBox.from_corners((0.8, 0.8, 0.8), (1.0, 1.0, 1.0), "tf"),))
    capped = gl.render(volume, tf, camera, SIZE, settings(samples=128), cuts=far_corner)
    hollow = gl.render(volume, tf, camera, SIZE, settings(samples=128),
                       cuts=Cuts(cutaways=(CutBox.from_corners((0.8, 0.8, 0.8), (1.0, 1.0, 1.0)),)))
    np.testing.assert_array_equal(capped, hollow)


@pytest.mark.parametrize("compositing", ["ftb", "btf", "mip", "iso"])
def test_a_cut_keeping_nothing_renders_transparent(gl, compositing):
    volume, tf, camera = sphere(), smooth_tf(), perspective_oblique()
    nothing = Cuts(planes=(ClipPlane(CENTRE, (0, 0, 1)), ClipPlane((0.5, 0.5, 0.6), (0, 0, -1)),
                           ClipPlane((0.5, 0.5, 0.55), (0, 0, 1))),
                   crops=(CutBox.from_corners((0, 0, 0), (0.2, 0.2, 0.2)),))
    image = gl.render(volume, tf, camera, SIZE, settings(compositing=compositing, samples=64), cuts=nothing)
    assert np.all(image == 0.0)
    assert gl.render(volume, tf, camera, SIZE, settings(compositing=compositing, samples=64))[..., 3].max() > 0.1


def test_coherence_stays_correct_with_intervals(gl):
    volume, tf, camera = sphere(), sharp_tf(), perspective_oblique()
    base = RenderSettings(shading="none", rays=4, samples=128, jitter=True, termination=1.0)
    for cuts in (None, central_cutaway()):
        off = gl.render(volume, tf, camera, SIZE, base.replace(coherence=False), cuts=cuts)
        on = gl.render(volume, tf, camera, SIZE, base.replace(coherence=True), cuts=cuts)
        assert rmse(on, off) < 2e-3, cuts


def bucky_fetches(gl, cuts: Cuts | None) -> float:
    dataset = bucky()
    request = make_request(dataset.volume, dataset.tf, dataset.camera,
                           RenderSettings(shading="none", samples=256, empty_skipping=True), cuts=cuts)
    return float(work_counts(gl, request, (64, 64))[..., FETCHES].sum())


def test_a_crop_to_one_octant_saves_the_work_of_the_rest(gl):
    full = bucky_fetches(gl, None)
    octant = bucky_fetches(gl, Cuts(crops=(CutBox.from_corners((0, 0, 0), CENTRE),)))
    whole = bucky_fetches(gl, Cuts(crops=(CutBox.from_corners((0, 0, 0), (1, 1, 1)),)))
    assert octant <= 0.4 * full, octant / full
    assert whole <= 1.05 * full, whole / full


def test_uncut_frames_compile_no_cut_code():
    base = ("CLASSIFICATION_PREINT", "COMPOSITING_FTB")
    assert variant_defines(base, None, "linear", cuts=Cuts()) == variant_defines(base, None, "linear")
    assert "CUTS" not in variant_defines(base, None, "linear", cuts=Cuts())
    assert "CUTS" in variant_defines(base, None, "linear", cuts=tilted_plane())


@pytest.mark.parametrize("args, words", [
    (["--clip-plane", "0.5", "0.5", "0.5", "0", "0", "0"], "--clip-plane 0.5 0.5 0.5 0 0 0: clip plane normal"),
    (["--clip-plane", "0.5", "nan", "0.5", "0", "0", "1"], "--clip-plane"),
    (["--crop", "0.6", "0", "0", "0.4", "1", "1"], "--crop 0.6 0 0 0.4 1 1: box corners must increase"),
    (["--crop", "0", "0", "0", "1.5", "1", "1"], "--crop 0 0 0 1.5 1 1: box corners must be fractions"),
    (["--cutaway", "0", "0", "0", "inf", "1", "1"], "--cutaway"),
    ([arg for _ in range(7) for arg in ("--clip-plane", "0.5", "0.5", "0.5", "0", "0", "1")],
     "--clip-plane given 7 times; at most 6"),
    ([arg for _ in range(3) for arg in ("--cutaway", "0", "0", "0", "1", "1", "1")], "--cutaway given 3 times"),
])
def test_malformed_cuts_are_exit_2_naming_the_option(tmp_path, capsys, args, words):
    out = tmp_path / "x.npy"
    assert main(["render", "--size", "8", "8", *args, "--out", str(out)]) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()


def test_the_cli_renders_cuts_as_the_api_does(gl, tmp_path, capsys):
    out = tmp_path / "cut.npy"
    args = ["--cutaway", "0.5", "0.5", "0.5", "1", "1", "1", "--clip-plane", "0.5", "0.5", "0.1", "0", "0", "1",
            "--cap", "grey"]
    assert main(["render", "--size", "24", "24", "--samples", "64", "--rays", "1", "--no-jitter", *args,
                 "--out", str(out)]) == 0
    assert "cuts: 1 clip plane, 1 cutaway (cap grey)" in capsys.readouterr().out
    whole = tmp_path / "whole.npy"
    assert main(["render", "--size", "24", "24", "--samples", "64", "--rays", "1", "--no-jitter",
                 "--out", str(whole)]) == 0
    assert np.abs(np.load(out) - np.load(whole)).max() > 0.1
    empty = tmp_path / "empty.npy"
    assert main(["render", "--size", "8", "8", "--clip-plane", "0.5", "0.5", "2", "0", "0", "1",
                 "--out", str(empty)]) == 0
    assert np.all(np.load(empty) == 0.0)


def test_array_uniforms_whose_tail_the_compiler_dropped_take_the_kept_elements(gl, tmp_path):
    """A variant that reads only the first elements of a uniform array (cuts.glsl's, sized by the
    limits) may have the rest dropped: writing the whole array must still work."""
    (tmp_path / "two_of_eight.glsl").write_text(
        "#ifdef VERTEX_SHADER\n#include \"fullscreen.glsl\"\n#endif\n#ifdef FRAGMENT_SHADER\n"
        "uniform vec4 u_items[8];\nout vec4 colour;\nvoid main() { colour = u_items[0] + u_items[1]; }\n#endif\n")
    program = gl.programs.get("two_of_eight", (), (tmp_path, *SHIPPED))
    values = np.arange(32, dtype=np.float32).reshape(8, 4)
    write_uniform(program, "u_items", values)
    kept = program.gl["u_items"].array_length
    np.testing.assert_array_equal(np.frombuffer(program.gl["u_items"].read(), np.float32), values[:kept].ravel())
