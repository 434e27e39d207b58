"""Several placed volumes in one frame (core/scene.py): their overlap integrated sample by sample
on the GPU, against the float64 reference of the fields, and through the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scenes import perspective_oblique, rmse, settings, sharp_tf, smooth_tf

from core import Camera, SettingsError
from core.bench.instrumentation import FETCHES, work_counts
from core.builtin import builtin_volume
from core.channels import ChannelStyle
from core.cuts import ClipPlane, CutBox, Cuts
from core.gpu.volume_texture import LANE_CHANNELS
from core.lighting import Light
from core.reference import render_reference, render_scene_reference
from core.request import RenderRequest, make_request
from core.scene import (
    MAX_PLACED_CHANNELS,
    MAX_SCENE_VOLUMES,
    PlacedVolume,
    SceneRequest,
    camera_in,
    make_scene_request,
    overlap_groups,
    placement,
)
from core.volume import Volume

ROOT = Path(__file__).resolve().parents[1]
SIZE = (28, 28)
SAMPLES = 96


def field() -> Volume:
    return builtin_volume("marschner-lobb", dims=(24, 24, 24))


def small() -> Volume:
    return builtin_volume("sphere", dims=(16, 16, 16))


def halved(tf, volume: Volume):
    """``tf`` with half its extinction: twice its opacity unit."""
    return tf.replace(unit=2.0 * tf.resolve_unit(volume.default_unit))


def rotated_inside() -> np.ndarray:
    """A box of side 0.45 turned 0.5 rad about z, centred in the unit cube."""
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]]
    centre, back = np.eye(4), np.eye(4)
    centre[:3, 3], back[:3, 3] = 0.5, -0.5
    return centre @ turn @ np.diag([0.45, 0.45, 0.45, 1.0]) @ back


@pytest.fixture(scope="module")
def raycaster():
    from core.gpu import Raycaster

    with Raycaster() as rc:
        yield rc


# -- the model -----------------------------------------------------------------------------------
def test_one_volume_alone_is_todays_request_with_the_camera_in_its_box():
    volume, camera = field(), perspective_oblique()
    alone = make_scene_request([PlacedVolume(volume, smooth_tf())], camera, settings(samples=SAMPLES))
    today = make_request(volume, smooth_tf(), camera, settings(samples=SAMPLES))
    assert isinstance(alone, RenderRequest) and not alone.channels
    assert alone.settings.to_dict() == today.settings.to_dict() and alone.window == today.window
    np.testing.assert_allclose(alone.camera.view, today.camera.view)
    matrix = placement((2.0, -1.0, 3.0), (4.0, 4.0, 4.0), volume)
    placed = make_scene_request([PlacedVolume(volume, smooth_tf(), matrix)], camera_in(camera, np.linalg.inv(matrix)),
                                settings(samples=SAMPLES))
    np.testing.assert_allclose(placed.camera.inverse_view_projection(8, 8), today.camera.inverse_view_projection(8, 8),
                               atol=1e-9)
    # its lights (box space) light it as make_request's would
    lights = (Light("directional", (0.3, -1.0, -0.2), (1.0, 0.5, 0.2)),)
    lit = make_scene_request([PlacedVolume(volume, smooth_tf())], camera, settings(samples=SAMPLES, shading="phong"),
                             lights=lights)
    assert lit.shading == make_request(volume, smooth_tf(), camera, settings(samples=SAMPLES, shading="phong"),
                                       lights=lights).shading
    assert lit.shading != make_request(volume, smooth_tf(), camera, settings(samples=SAMPLES, shading="phong")).shading


def test_a_frame_is_validated_once_naming_the_volume():
    volume, camera = field(), perspective_oblique()
    plain = PlacedVolume(volume, smooth_tf())
    unlit = settings(samples=SAMPLES)
    with pytest.raises(SettingsError, match=f"1 to {MAX_SCENE_VOLUMES} volumes"):
        make_scene_request([plain] * (MAX_SCENE_VOLUMES + 1), camera, unlit)
    with pytest.raises(SettingsError, match="PlacedVolume"):
        make_scene_request([plain, volume], camera, unlit)
    with pytest.raises(SettingsError, match="composites ftb or btf"):
        make_scene_request([plain, plain], camera, settings(compositing="mip"))
    cut = PlacedVolume(volume, smooth_tf(), cuts=Cuts(cutaways=(CutBox.from_corners((0, 0, 0), (0.5, 0.5, 0.5)),)),
                       name="cut one")
    with pytest.raises(SettingsError, match="cut one: cutaways"):
        make_scene_request([plain, cut], camera, unlit)
    capped = PlacedVolume(volume, smooth_tf(), cuts=Cuts(planes=(ClipPlane((0.5, 0.5, 0.5), (1, 0, 0), "tf"),)))
    with pytest.raises(SettingsError, match="caps"):
        make_scene_request([plain, capped], camera, unlit)
    five = Volume(np.zeros((4, 4, 4, 5), np.float32) + np.arange(5, dtype=np.float32), name="five")
    with pytest.raises(SettingsError, match=f"five: .*at most {MAX_PLACED_CHANNELS}"):
        make_scene_request([plain, PlacedVolume(five, smooth_tf())], camera, unlit)
    mip = PlacedVolume(volume, channels=(ChannelStyle(smooth_tf(), blend="mip"),))
    with pytest.raises(SettingsError, match="mip channels"):
        make_scene_request([plain, mip], camera, unlit)
    with pytest.raises(SettingsError, match="flattens"):
        make_scene_request([plain, PlacedVolume(volume, smooth_tf(), np.diag([1.0, 0.0, 1.0, 1.0]))], camera, unlit)
    with pytest.raises(SettingsError, match="affine"):
        make_scene_request([plain, PlacedVolume(volume, smooth_tf(), np.ones((4, 4)))], camera, unlit)
    with pytest.raises(SettingsError, match="size must be positive"):
        placement((0, 0, 0), (1, 0, 1), volume)
    # a placed volume is one texture lane of the GPU
    assert MAX_PLACED_CHANNELS == LANE_CHANNELS


def test_the_frame_box_bounds_every_placed_box_and_its_spans_are_exact():
    big, inner = field(), small()
    frame = make_scene_request([PlacedVolume(big, smooth_tf(), placement((0, 0, 0), (2, 2, 2), big)),
                                PlacedVolume(inner, sharp_tf(), placement((3, 0.5, 0.5), (1, 1, 1), inner))],
                               perspective_oblique(), settings(samples=SAMPLES))
    assert isinstance(frame, SceneRequest)
    np.testing.assert_allclose(frame.extent, (1.0, 0.5, 0.5))
    # a ray along x at the height of both boxes: the big one over frame x in [0, 0.5], the small from 0.75
    spans = frame.spans(np.array([[-1.0, 0.2, 0.2]]), np.array([[1.0, 0.0, 0.0]]), np.array([0.0]), np.array([9.0]))
    np.testing.assert_allclose(spans[0], [[1.0, 1.5], [1.75, 2.0]], atol=1e-12)



def test_overlap_groups_are_the_clusters_of_boxes_that_share_an_inside():
    volume = small()
    at = [placement(corner, (1, 1, 1), volume) for corner in ((0, 0, 0), (0.5, 0.5, 0.5), (3, 0, 0), (1, 0, 0))]
    # a box turned 45 degrees about z, its left corner at (3.8, 1.5) beside the top right corner of the
    # one at x = 3: their bounding boxes overlap, they do not
    turn = np.eye(4)
    turn[:2, :2] = np.sqrt(0.5) * np.array([[1.0, -1.0], [1.0, 1.0]])
    shift = np.eye(4)
    shift[:3, 3] = (3.8 + np.sqrt(0.5), 1.5 - np.sqrt(0.5), 0.0)
    turned = shift @ turn @ placement((0, 0, 0), (1, 1, 1), volume)
    placed = [PlacedVolume(volume, smooth_tf(), m) for m in (*at, turned)]
    # 0 and 1 overlap; 3 only touches 0 (x = 1) but overlaps 1; 2 and the turned one stand apart
    assert overlap_groups(placed) == [[0, 1, 3], [2], [4]]
    assert overlap_groups(placed[:1]) == [[0]]

# -- the GPU against itself and the reference ------------------------------------------------------
def test_two_copies_at_one_place_with_half_the_extinction_are_one_copy(raycaster):
    volume, camera = field(), perspective_oblique()
    half = halved(smooth_tf(), volume)
    one = raycaster.render_request(make_scene_request([PlacedVolume(volume, smooth_tf())], camera,
                                                      settings(samples=SAMPLES)), SIZE)
    two = raycaster.render_request(make_scene_request([PlacedVolume(volume, half), PlacedVolume(volume, half)],
                                                      camera, settings(samples=SAMPLES)), SIZE)
    assert one[..., 3].max() > 0.5
    np.testing.assert_allclose(two, one, atol=1e-3)
    # a copy of a third of the extinction with one of two thirds: the same frame
    third = smooth_tf().replace(unit=3.0 * smooth_tf().resolve_unit(volume.default_unit))
    thirds = raycaster.render_request(make_scene_request(
        [PlacedVolume(volume, third), PlacedVolume(volume, channels=(ChannelStyle(third, weight=2.0),))],
        camera, settings(samples=SAMPLES)), SIZE)
    np.testing.assert_allclose(thirds, one, atol=1e-3)


def test_a_small_rotated_volume_inside_a_big_one_matches_the_reference_of_the_two_fields(raycaster):
    big, inner, camera = field(), small(), perspective_oblique()
    frame = make_scene_request([PlacedVolume(big, smooth_tf()), PlacedVolume(inner, sharp_tf(), rotated_inside())],
                               camera, settings(samples=SAMPLES))
    reference = render_scene_reference(frame, SIZE)
    image = raycaster.render_request(frame, SIZE)
    # the big volume alone at its own samples: the error of one field at the step the frame
    # marches it at wherever the small one is absent
    alone = make_request(big, smooth_tf(), camera, settings(samples=SAMPLES))
    alone_error = rmse(raycaster.render_request(alone, SIZE), render_reference(big, smooth_tf(), camera, SIZE))
    big_reference = render_reference(big, smooth_tf(), camera, SIZE)
    assert rmse(reference, big_reference) > 20 * alone_error  # the small volume shows
    assert rmse(image, reference) < 1.5 * alone_error + 1e-4


def test_a_piece_is_marched_at_the_step_of_its_finest_volume(raycaster):
    """Outside the small volume's box the big one is fetched as often as in its own frame (at its
    own step, not the small one's finer step)."""
    big, inner, camera = field(), small(), perspective_oblique()
    plain = settings(samples=SAMPLES, empty_skipping=False)  # a frame of several skips nothing
    placed_big, placed_small = PlacedVolume(big, smooth_tf()), PlacedVolume(inner, sharp_tf(), rotated_inside())
    frame = make_scene_request([placed_big, placed_small], camera, plain)
    assert frame.steps[1] < 0.5 * frame.steps[0]  # the small volume's step is the finer
    fetches = {name: work_counts(raycaster, request, SIZE)[..., FETCHES] for name, request in (
        ("frame", frame), ("small", make_scene_request([placed_small], camera, plain)),
        ("big", make_request(big, None, camera, plain, channels=(ChannelStyle(smooth_tf()),))))}
    outside = fetches["small"] == 0.0  # rays that miss the small volume's box
    assert 0.2 < outside.mean() < 0.9
    np.testing.assert_allclose(fetches["frame"][outside].sum(), fetches["big"][outside].sum(), rtol=0.01)
    # rays through the small box: the big one at its step outside that box, one sample of both
    # at the small one's step inside it
    total = {name: float(counts[~outside].sum()) for name, counts in fetches.items()}
    assert max(total["big"], total["small"]) < total["frame"] < total["big"] + total["small"]


def test_two_lit_copies_at_one_place_with_half_the_extinction_are_one_lit_copy(raycaster):
    volume, camera = field(), perspective_oblique()
    half = halved(smooth_tf(), volume)
    lit = settings(samples=SAMPLES, shading="phong")
    one = raycaster.render_request(make_scene_request([PlacedVolume(volume, smooth_tf())], camera, lit), SIZE)
    frame = make_scene_request([PlacedVolume(volume, half), PlacedVolume(volume, half)], camera, lit)
    assert isinstance(frame, SceneRequest) and frame.shading is not None
    two = raycaster.render_request(frame, SIZE)
    unlit = raycaster.render_request(make_scene_request([PlacedVolume(volume, smooth_tf())], camera,
                                                        settings(samples=SAMPLES)), SIZE)
    assert np.abs(one - unlit).max() > 0.1  # the lighting shows
    np.testing.assert_allclose(two, one, atol=1e-3)


@pytest.mark.parametrize("stretch", [(1.0, 1.0, 1.0), (1.4, 0.6, 1.0)])
def test_a_lit_small_rotated_volume_inside_a_big_one_matches_the_reference(raycaster, stretch):
    big, inner, camera = field(), small(), perspective_oblique()
    lit = settings(samples=SAMPLES, shading="phong")
    # a non-uniform stretch about the small box's centre: its normals bend in frame space
    centre, back = np.eye(4), np.eye(4)
    centre[:3, 3], back[:3, 3] = 0.5, -0.5
    placed = rotated_inside() @ centre @ np.diag([*stretch, 1.0]) @ back
    parts = [PlacedVolume(big, smooth_tf()), PlacedVolume(inner, sharp_tf(), placed)]
    frame = make_scene_request(parts, camera, lit)
    reference = render_scene_reference(frame, SIZE)
    image = raycaster.render_request(frame, SIZE)
    # the big volume alone at its own samples: the step the frame marches it at where it is alone
    alone = make_request(big, smooth_tf(), camera, lit)
    alone_error = rmse(raycaster.render_request(alone, SIZE),
                       render_reference(big, smooth_tf(), camera, SIZE, shading=alone.shading))
    unlit_reference = render_scene_reference(make_scene_request(parts, camera, settings(samples=SAMPLES)), SIZE)
    assert rmse(reference, unlit_reference) > 20 * alone_error  # the lighting shows
    assert rmse(image, reference) < 1.5 * alone_error + 1e-4


def test_scene_lights_are_moved_into_the_frame():
    big, inner, camera = field(), small(), perspective_oblique()
    lit = settings(samples=32, shading="phong")
    parts = [PlacedVolume(big, smooth_tf(), placement((2.0, 0.0, 0.0), (2.0, 2.0, 2.0), big)),
             PlacedVolume(inner, sharp_tf(), placement((2.5, 0.5, 0.5), (1.0, 1.0, 1.0), inner))]
    lights = (Light("point", (3.0, 1.0, 5.0)), Light("directional", (0.0, 0.0, -1.0)))
    frame = make_scene_request(parts, camera, lit, lights=lights)
    moved = frame.shading.lights
    np.testing.assert_allclose(moved[0].vector, (frame.scene_to_frame @ (3.0, 1.0, 5.0, 1.0))[:3], atol=1e-12)
    np.testing.assert_allclose(np.array(moved[1].vector) / np.linalg.norm(moved[1].vector), (0.0, 0.0, -1.0))
    # one volume alone: the lights in its box, as the add-on's
    alone = make_scene_request(parts[:1], camera, lit, lights=lights)
    np.testing.assert_allclose(alone.shading.lights[0].vector, (0.5, 0.5, 2.5), atol=1e-12)


def test_volumes_that_do_not_overlap_render_as_each_alone_composited(raycaster):
    volume = field()
    left = PlacedVolume(volume, smooth_tf(), placement((0, 0, 0), (1, 1, 1), volume))
    plane = ClipPlane((0.5, 0.5, 0.47), (1.0, 0.0, 1.0))  # no pixel's ray runs in it
    right = PlacedVolume(volume, sharp_tf(), placement((1.5, 0, 0), (1, 1, 1), volume), cuts=Cuts(planes=(plane,)))
    # looking along +y from in front: the two boxes side by side on screen, nothing in front of another
    camera = Camera.orthographic((1.25, -3.0, 0.5), (1.25, 0.5, 0.5), (0.0, 0.0, 1.0), 1.4)
    size = (56, 28)
    both = make_scene_request([left, right], camera, settings(samples=SAMPLES))
    image = raycaster.render_request(both, size)
    requests = [make_scene_request([placed], camera, settings(samples=SAMPLES)) for placed in (left, right)]
    alone = [raycaster.render_request(request, size) for request in requests]
    assert min(a[..., 3].max() for a in alone) > 0.3
    assert np.all(alone[0][..., 3] * alone[1][..., 3] == 0.0)  # no pixel shows both: composited, they add
    assert rmse(image, alone[0] + alone[1]) < 2e-3
    alone_references = sum(render_reference(r.volume, r.tf, r.camera, size, cuts=r.cuts) for r in requests)
    reference = render_scene_reference(both, size)
    np.testing.assert_allclose(reference, alone_references, atol=2e-4)  # both converged to 2e-4
    assert rmse(image, reference) < 1.2 * rmse(alone[0] + alone[1], alone_references) + 1e-4
    # the cut removes part of the right volume
    uncut = raycaster.render_request(make_scene_request([left, PlacedVolume(volume, sharp_tf(), right.to_scene)],
                                                        camera, settings(samples=SAMPLES)), size)
    assert rmse(uncut, image) > 10 * rmse(image, reference)



def test_four_volumes_one_of_two_channels_one_cropped_match_the_reference(raycaster):
    sphere, ml = builtin_volume("sphere", dims=(12, 12, 12)), builtin_volume("marschner-lobb", dims=(14, 14, 14))
    pair = Volume(np.stack([ml.data, np.ascontiguousarray(ml.data[::-1])], axis=-1), window=(0.0, 1.0))
    crop = Cuts(crops=(CutBox.from_corners((0, 0, 0), (0.6, 1, 1)),))
    parts = [PlacedVolume(ml, smooth_tf()),
             PlacedVolume(sphere, sharp_tf(), placement((0.3, 0.3, 0.3), (0.5, 0.5, 0.5), sphere)),
             PlacedVolume(pair, channels=(ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), blend="additive")),
                          to_scene=placement((0.5, 0.1, 0.2), (0.6, 0.6, 0.6), pair)),
             PlacedVolume(sphere, smooth_tf(), rotated_inside(), cuts=crop)]
    camera, size = perspective_oblique(), (24, 24)
    frame = make_scene_request(parts, camera, settings(samples=SAMPLES))
    image, reference = raycaster.render_request(frame, size), render_scene_reference(frame, size)
    # each volume alone at its own samples (its step wherever it is alone): the error of one field
    worst = 0.0
    for placed in parts:
        alone = make_scene_request([placed], camera, settings(samples=SAMPLES))
        worst = max(worst, rmse(raycaster.render_request(alone, size),
                                render_reference(alone.volume, None if alone.channels else alone.tf, alone.camera,
                                                 size, cuts=alone.cuts, channels=alone.channels or None)))
    assert reference[..., 3].max() > 0.9
    assert rmse(image, reference) < 1.5 * worst + 1e-4

# -- the CLI ---------------------------------------------------------------------------------------
def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("shading", ["none", "phong"])
def test_the_cli_renders_two_copies_with_half_the_extinction_as_one(tmp_path, shading):
    volume = builtin_volume("sphere", dims=(20, 20, 20))
    full = smooth_tf()
    (tmp_path / "full.json").write_text(json.dumps(full.to_dict()))
    (tmp_path / "half.json").write_text(json.dumps(halved(full, volume).to_dict()))
    # lit: a point light in scene units, beside the boxes (one volume's box space is not the frame's)
    (tmp_path / "lights.json").write_text(json.dumps({"lights": [{"type": "point", "position": [3.0, -1.0, 4.0]}]}))
    common = ("--size", "24", "24", "--samples", "96", "--shading", shading,
              *(("--light", "lights.json") if shading != "none" else ()))
    one = run_cli("render", "--volume", "builtin:sphere", "--dims", "20", "20", "20", "--tf", "full.json",
                  "--place", "0", "0", "0", "2", "2", "2", *common, "--out", "one.npy", cwd=tmp_path)
    assert one.returncode == 0, one.stderr
    two = run_cli("render", "--volume", "builtin:sphere", "--dims", "20", "20", "20", "--tf", "half.json",
                  "--place", "0", "0", "0", "2", "2", "2", *common[:3], "--volume", "builtin:sphere", "--tf",
                  "half.json", "--dims", "20", "20", "20", "--place", "0", "0", "0", "2", "2", "2", *common[3:],
                  "--out", "two.npy", cwd=tmp_path)
    assert two.returncode == 0, two.stderr
    assert "2 volumes in one frame" in two.stdout
    first, second = np.load(tmp_path / "one.npy"), np.load(tmp_path / "two.npy")
    assert first[..., 3].max() > 0.3
    np.testing.assert_allclose(second, first, atol=1e-3)


@pytest.mark.parametrize(("extra", "named"), [
    (("--place", "0", "0", "0", "1", "0", "1"), "--place"),
    (("--place", "0", "0", "0", "1", "nan", "1"), "--place"),
    (("--cutaway", "0", "0", "0", "0.5", "0.5", "0.5"), "--cutaway"),
    (("--volume", "builtin:sphere") * MAX_SCENE_VOLUMES, "--volume"),
    (("--tf", "missing.json"), "missing.json"),
])
def test_bad_input_to_a_placed_volume_exits_2_naming_it(tmp_path, extra, named):
    result = run_cli("render", "--volume", "builtin:sphere", "--dims", "8", "8", "8", "--size", "8", "8",
                     "--volume", "builtin:sphere", "--dims", "8", "8", "8", *extra, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert named in result.stderr
    assert not (tmp_path / "volray.png").exists()
