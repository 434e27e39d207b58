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
from core.bench.instrumentation import FETCHES, fragments_shaded, read_target, work_counts
from core.cli import main
from core.cuts import ClipPlane, CutBox, Cuts
from core.gpu.coverage import screen_rect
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


def test_only_the_pixels_where_the_kept_region_projects_are_shaded(gl):
    """The fragments the GPU shades (a samples-passed query): an octant crop's screen
    rectangle, the uncropped box's, none for a cut that keeps nothing."""
    dataset = bucky()
    size = (64, 64)

    def shaded(cuts: Cuts) -> int:
        return fragments_shaded(gl, make_request(dataset.volume, dataset.tf, dataset.camera,
                                                 RenderSettings(shading="none", samples=64), cuts=cuts), size)

    frame = size[0] * size[1]
    uncut = shaded(Cuts())
    octant = shaded(Cuts(crops=(CutBox.from_corners((0, 0, 0), CENTRE),)))
    nothing = shaded(Cuts(planes=(ClipPlane(CENTRE, (0, 0, 1)), ClipPlane((0.5, 0.5, 0.4), (0, 0, -1)))))
    assert 0 < octant <= 0.25 * frame and octant < 0.4 * uncut, (octant, uncut)
    assert uncut < 0.9 * frame  # the box does not fill Bucky's view
    assert nothing == 0


def random_cuts(rng) -> Cuts:
    tilt = rng.uniform(-0.2, 0.2, (3, 3))
    return Cuts(planes=(ClipPlane(tuple(rng.uniform(0.3, 0.7, 3)), tuple(rng.normal(size=3))),),
                crops=(CutBox(tuple(rng.uniform(0.3, 0.7, 3)), tuple(map(tuple, np.eye(3) * 0.3 + tilt))),))


def test_every_pixel_whose_rays_keep_anything_lies_in_the_screen_rectangle():
    """core.gpu.coverage against Cuts.kept in float64, at the corners of the pixels (where a
    sub-pixel ray may go), for random planes and tilted crops; a camera inside the box draws
    the whole frame."""
    size, extent = (48, 40), (1.0, 0.8, 0.6)
    rng = np.random.default_rng(5)
    cameras = [perspective_oblique(), Camera.orthographic((0.5, -2.0, 0.3), (0.5, 0.4, 0.3), (0, 0, 1), 1.3),
               Camera.perspective((0.2, 0.3, 2.5), (0.5, 0.4, 0.3), (0, 1, 0), 50.0)]
    tight = 0
    for camera in cameras:
        for cuts in [Cuts(), *(random_cuts(rng) for _ in range(3))]:
            x, y, width, height = screen_rect(camera, extent, cuts, size)
            inside = np.zeros((size[1], size[0]), bool)
            inside[size[1] - y - height:size[1] - y, x:x + width] = True  # row 0 at the top
            for offset in ((-0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (0.5, -0.5)):
                origin, direction = camera.pixel_rays(*size, offset)
                origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
                t0, t1 = box_intersection(origin, direction, np.asarray(extent))
                kept = cuts.kept(origin, direction, np.maximum(t0, 0.0), np.maximum(t1, t0))
                keeps = (~kept.empty).any(axis=-1).reshape(size[1], size[0])
                assert not np.any(keeps & ~inside), (camera, cuts)
            tight += width * height < 0.7 * size[0] * size[1]
    assert tight >= 6  # the rectangles do leave pixels out
    inside_box = Camera.perspective((0.5, 0.4, 0.3), (1.0, 0.4, 0.3), (0, 0, 1), 40.0)
    assert screen_rect(inside_box, extent, Cuts(), size) == (0, 0, *size)


CUTS_OF_FRAMES = {"uncut": Cuts(), "octant crop": Cuts(crops=(CutBox.from_corners((0, 0, 0), CENTRE),)),
                  "tilted plane": tilted_plane(), "crop and cutaway": Cuts(
                      crops=(CutBox.from_corners((0.1, 0.2, 0.1), (0.8, 0.7, 0.9)),), cutaways=central_cutaway().cutaways)}


@pytest.mark.parametrize("compositing", ["ftb", "btf", "mip", "iso"])
def test_shading_only_the_kept_rectangle_changes_no_pixel(gl, monkeypatch, compositing):
    """Each frame equals the same frame shaded in every pixel, also where the target held
    another frame's pixels before and within a band the caller scissored (as addon/worker.py)."""
    volume, tf, camera = sphere(), smooth_tf(), perspective_oblique()
    shading = Shading(model="phong") if compositing != "mip" else None
    inside = Camera.perspective((0.4, 0.5, 0.5), (1.0, 0.6, 0.5), (0, 0, 1), 40.0)
    frames = [(name, cuts, camera) for name, cuts in CUTS_OF_FRAMES.items()] + [("camera inside", Cuts(), inside)]

    def draw(cuts: Cuts, view: Camera, band=None):
        request = make_request(volume, None if compositing == "iso" else tf, view,
                               settings(compositing=compositing, samples=64, iso=0.5, rays=2, jitter=True),
                               shading=shading, cuts=cuts)
        gl.render(volume, tf, camera, SIZE, settings(samples=16))  # the target holds another frame
        if compositing == "iso":
            gl.render_isosurface(request, SIZE)
            image, depth = gl.render_isosurface(request, SIZE)
            return np.concatenate([image, np.where(np.isfinite(depth), depth, -1.0)[..., None]], axis=-1)
        if band is None:
            return gl.render_request(request, SIZE)
        target = gl.target(SIZE)
        target.scissor = band
        try:
            gl.draw_request(target, request)
        finally:
            target.scissor = None
        return read_target(target)[::-1]

    band = (0, 10, SIZE[0], 12)
    shaded = {name: (draw(cuts, view), draw(cuts, view, band)) for name, cuts, view in frames}
    with monkeypatch.context() as patch:
        patch.setattr("core.gpu.raycaster.screen_rect", lambda camera, extent, cuts, size: (0, 0, *size))
        everywhere = {name: (draw(cuts, view), draw(cuts, view, band)) for name, cuts, view in frames}
    rows = slice(SIZE[1] - band[1] - band[3], SIZE[1] - band[1])
    for name, _, _ in frames:
        np.testing.assert_array_equal(shaded[name][0], everywhere[name][0], err_msg=name)
        np.testing.assert_array_equal(shaded[name][1][rows], everywhere[name][1][rows], err_msg=name)
        assert shaded[name][0][..., 3].max() > 0.05, name  # the frame shows something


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
