"""The GL ray caster against the float64 reference and against the model's exact answers."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import SIZE, reference, rmse, scene, settings, sharp_tf

from core import Camera, ControlPoint, RenderSettings, SettingsError, TransferFunction, Volume
from core.preintegration import preintegrated_table
from core.reference import box_intersection, render_reference
from core.request import make_request

MODES = [("post", "exp"), ("preint", "exp"), ("preint-approx", "exp"),
         ("post", "taylor"), ("preint", "taylor"), ("preint-approx", "taylor")]
SCENE_NAMES = ["sphere-sharp-ortho", "ml-smooth-perspective"]


def render(gl, name, **kw):
    volume, tf, camera = scene(name)
    return gl.render(volume, tf, camera, SIZE, settings(**kw))


# -- convergence and accuracy -------------------------------------------------------------------
@pytest.mark.parametrize("name", SCENE_NAMES)
@pytest.mark.parametrize("classification, opacity", MODES)
def test_each_mode_converges_to_the_reference(gl, name, classification, opacity):
    ref = reference(name)
    errors = [rmse(render(gl, name, classification=classification, opacity=opacity, samples=s,
                          table_size=512), ref) for s in (16, 64, 1024)]
    assert errors[0] > errors[1] > errors[2]
    # the Taylor form is first order in the step, 1 - exp(-tau d) exact for constant segments
    assert errors[2] < (2.5e-3 if opacity == "taylor" else 5e-4)


def test_error_floor_is_the_table_resolution(gl):
    ref = reference("sphere-sharp-ortho")
    fine = rmse(render(gl, "sphere-sharp-ortho", samples=1024, table_size=4096), ref)
    assert fine < 1e-4


def test_preintegration_beats_post_classification_on_a_sharp_tf(gl):
    ref = reference("sphere-sharp-ortho")
    for samples in (32, 128):
        post = rmse(render(gl, "sphere-sharp-ortho", classification="post", samples=samples), ref)
        pre = rmse(render(gl, "sphere-sharp-ortho", classification="preint", samples=samples), ref)
        approx = rmse(render(gl, "sphere-sharp-ortho", classification="preint-approx", samples=samples), ref)
        assert pre * 5 < post and approx * 5 < post, (samples, post, pre, approx)


def test_gpu_preintegration_table_matches_float64(gl):
    tf, unit, step = sharp_tf(), 1 / 32, 0.02
    for opacity in ("exp", "taylor"):
        s = RenderSettings(shading="none", table_size=64, opacity=opacity)
        gpu = gl.preint_table(tf, unit, step, s)
        exact = preintegrated_table(tf.table(64, unit), step, 64, substeps=2048, taylor=opacity == "taylor")
        assert np.abs(gpu - exact).max() < 2e-3
    assert gl.last_table_ms is not None


# -- compositing and ray strategies -------------------------------------------------------------
@pytest.mark.parametrize("name", SCENE_NAMES)
@pytest.mark.parametrize("classification", ["post", "preint", "preint-approx"])
def test_front_to_back_equals_back_to_front(gl, name, classification):
    for kw in ({"rays": 1}, {"rays": 3, "coherence": True}):
        ftb = render(gl, name, classification=classification, compositing="ftb", samples=300, **kw)
        btf = render(gl, name, classification=classification, compositing="btf", samples=300, **kw)
        assert np.abs(ftb - btf).max() < 1e-4


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_r_rays_of_s_over_r_samples_match_one_ray_of_s(gl, name):
    ref = reference(name)
    one = render(gl, name, rays=1, samples=600)
    five = render(gl, name, rays=5, samples=600)
    assert np.abs(one - five).max() < 0.01 and rmse(one, five) < 1e-3
    # each of the five rays steps 5 d: together they are as good as one ray of S / R at most
    # (the field is assumed linear over 5 d), never worse
    one_coarse = render(gl, name, rays=1, samples=120)
    assert rmse(five, ref) < 1.1 * rmse(one_coarse, ref)


@pytest.mark.parametrize("name", SCENE_NAMES)
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_coherence_changes_no_pixel_beyond_tolerance(gl, name, compositing):
    off = render(gl, name, rays=5, samples=600, compositing=compositing, coherence=False)
    on = render(gl, name, rays=5, samples=600, compositing=compositing, coherence=True)
    assert np.abs(off - on).max() < 2e-3


def test_early_termination_bounds_the_error(gl):
    exact = render(gl, "ml-smooth-perspective", samples=512, termination=1.0)
    early = render(gl, "ml-smooth-perspective", samples=512, termination=0.95)
    assert 0 < np.abs(exact - early).max() <= 0.05 + 1e-4


def test_jitter_is_deterministic_and_antialiases(gl):
    ref = reference("ml-smooth-perspective")
    a = render(gl, "ml-smooth-perspective", rays=4, samples=512, jitter=True)
    b = render(gl, "ml-smooth-perspective", rays=4, samples=512, jitter=True)
    np.testing.assert_array_equal(a, b)
    # jittered rays sample the pixel's area, not its centre: close to, but not, the centre image
    assert 1e-3 < rmse(a, ref) < 0.03


def test_mip_matches_the_reference(gl):
    name = "ml-smooth-perspective"
    ref = reference(name, "mip")
    img = render(gl, name, compositing="mip", samples=2048)
    assert np.abs(img - ref).max() < 0.02 and rmse(img, ref) < 2e-3


# -- exact answers on a constant volume ---------------------------------------------------------
def constant_scene(value=128):
    volume = Volume(np.full((8, 8, 8), value, np.uint8))
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.6, 1.0), 0.3)], unit=0.1)
    return volume, tf


def exact_constant_image(volume, tf, camera, size):
    origin, direction = camera.pixel_rays(*size)
    t0, t1 = box_intersection(origin, direction, volume.extent)
    length = np.maximum(t1 - t0, 0.0)
    e = tf.emission_extinction(np.zeros(1), tf.unit)[0]
    a = -np.expm1(-e[3] * length)
    return np.concatenate([a[..., None] * e[:3], a[..., None]], axis=-1)


@pytest.mark.parametrize("classification", ["post", "preint", "preint-approx"])
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_constant_volume_gives_the_analytic_answer(gl, classification, compositing):
    volume, tf = constant_scene()
    camera = Camera.perspective((2.0, -1.5, 1.2), (0.5, 0.5, 0.5), (0, 0, 1), 40)
    exact = exact_constant_image(volume, tf, camera, (32, 24))
    for rays, samples in ((1, 37), (4, 200)):
        img = gl.render(volume, tf, camera, (32, 24), RenderSettings(
            classification=classification, compositing=compositing, rays=rays, samples=samples,
            jitter=False, termination=1.0))
        assert np.isfinite(img).all()
        assert np.abs(img - exact).max() < 2e-4


def test_preint_approx_stays_finite_where_s_f_equals_s_b(gl):
    # s_f == s_b everywhere: the quotients of section 5 are 0 / 0 without the explicit limit
    for value in (0, 77, 255):
        volume, tf = constant_scene(value)
        camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 0.8)
        for opacity in ("exp", "taylor"):
            img = gl.render(volume, tf, camera, (16, 16), RenderSettings(
                classification="preint-approx", opacity=opacity, rays=2, samples=64, jitter=False))
            assert np.isfinite(img).all()
            assert np.ptp(img[..., 3]) < 1e-5  # homogeneous: no flicker


def test_camera_inside_the_volume(gl):
    volume, tf = constant_scene()
    camera = Camera.perspective((0.5, 0.45, 0.55), (0.9, 0.6, 0.5), (0, 0, 1), 90)
    exact = exact_constant_image(volume, tf, camera, (24, 24))
    img = gl.render(volume, tf, camera, (24, 24), RenderSettings(shading="none", rays=2, samples=256, jitter=False))
    assert exact[..., 3].min() > 0  # every ray starts inside
    assert np.abs(img - exact).max() < 2e-4


def test_depth_stops_rays_at_opaque_geometry(gl):
    volume, tf = constant_scene()
    camera = Camera.orthographic((0.5, 0.5, 2.0), (0.5, 0.5, 0.5), (0, 1, 0), 2.0)
    size = (16, 16)
    # a surface at z = 0.75 over the right half of the image
    clip = camera.projection(1.0) @ camera.view @ np.array([0.5, 0.5, 0.75, 1.0])
    depth = np.ones((16, 16), np.float32)
    depth[:, 8:] = (clip[2] / clip[3] + 1) / 2
    img = gl.render(volume, tf, camera, size, RenderSettings(shading="none", rays=1, samples=128, jitter=False), depth=depth)
    tau = tf.emission_extinction(np.zeros(1), tf.unit)[0, 3]
    full, clipped = -np.expm1(-tau * 1.0), -np.expm1(-tau * 0.25)
    centre = slice(5, 11)  # inside the box's footprint
    np.testing.assert_allclose(img[centre, 5:8, 3], full, atol=2e-4)
    np.testing.assert_allclose(img[centre, 8:11, 3], clipped, atol=2e-4)


# -- every pixel written, nothing non-finite ----------------------------------------------------
@pytest.mark.parametrize("classification, opacity", MODES)
@pytest.mark.parametrize("compositing", ["ftb", "btf", "mip"])
def test_every_pixel_is_written_and_finite(gl, classification, opacity, compositing):
    volume, tf, camera = scene("ml-smooth-perspective")
    opaque = TransferFunction([ControlPoint(0.0, (1, 1, 1), 1.0), ControlPoint(1.0, (5, 0, 0), 1.0)])
    fbo = gl.target((23, 17))
    poison = -7.0
    for transfer in (tf, opaque):
        fbo.clear(poison, poison, poison, poison)
        gl.draw_request(fbo, make_request(volume, transfer, camera, RenderSettings(
            classification=classification, compositing=compositing, opacity=opacity, rays=3, samples=96)))
        img = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
        assert np.isfinite(img).all() and not (img == poison).any()
        assert img.min() >= 0.0


def test_looking_away_gives_transparent_black(gl):
    volume, tf, _ = scene("sphere-sharp-ortho")
    camera = Camera.perspective((0.5, 0.5, 3), (0.5, 0.5, 6), (0, 1, 0), 30)
    img = gl.render(volume, tf, camera, (8, 8), RenderSettings(shading="none"))
    assert (img == 0).all()


# -- geometry: orientation, proportions ---------------------------------------------------------
def test_image_axes_are_not_flipped(gl):
    data = np.zeros((16, 16, 16), np.uint8)
    data[:, 10:14, 10:14] = 255  # +x, +y corner, through all z
    volume = Volume(data)
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (1, 1, 1), 1.0)])
    camera = Camera.orthographic((0.5, 0.5, 3.0), (0.5, 0.5, 0.5), (0, 1, 0), 1.0)  # x right, y up
    img = gl.render(volume, tf, camera, (16, 16), RenderSettings(shading="none", rays=1, jitter=False))
    alpha = img[..., 3]
    top_right, bottom_left = alpha[:8, 8:].sum(), alpha[8:, :8].sum()
    assert top_right > 10 and bottom_left < 1e-3


def footprint(alpha: np.ndarray) -> tuple[int, int]:
    rows, cols = np.nonzero(alpha > 0.5)
    return cols.max() - cols.min() + 1, rows.max() - rows.min() + 1


def test_anisotropic_spacing_and_non_cubic_dims_keep_their_proportions(gl):
    volume = Volume(np.full((8, 32, 64), 200, np.uint8), spacing=(1.0, 1.5, 2.0))  # 64 x 48 x 16 mm
    np.testing.assert_allclose(volume.extent, [1.0, 0.75, 0.25])
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 1.0)], unit=0.01)
    top = Camera.orthographic((0.5, 0.375, 3.0), (0.5, 0.375, 0.125), (0, 1, 0), 1.25)
    side = Camera.orthographic((0.5, -3.0, 0.125), (0.5, 0.375, 0.125), (0, 0, 1), 1.25)
    s = RenderSettings(shading="none", rays=1, samples=256, jitter=False)
    assert footprint(gl.render(volume, tf, top, (100, 100), s)[..., 3]) == (80, 60)  # 1 : 0.75
    assert footprint(gl.render(volume, tf, side, (100, 100), s)[..., 3]) == (80, 20)  # 1 : 0.25


def test_anisotropic_volume_matches_the_reference(gl):
    rng = np.random.default_rng(3)
    data = np.clip(rng.normal(120, 40, (6, 20, 12)), 0, 255).astype(np.uint8)
    volume = Volume(data, spacing=(1.0, 0.5, 2.5))
    tf = TransferFunction([ControlPoint(0.3, (0.2, 0.4, 1.0), 0.0), ControlPoint(0.7, (1.0, 0.5, 0.1), 0.4)])
    camera = Camera.perspective((2.0, -1.0, 1.5), (0.5, 0.4, 0.3), (0, 0, 1), 40)
    ref = render_reference(volume, tf, camera, (24, 24))
    img = gl.render(volume, tf, camera, (24, 24), settings(samples=2048, table_size=1024))
    assert rmse(img, ref) < 2e-3


# -- caching ------------------------------------------------------------------------------------
def test_volume_uploads_once_and_tables_rebuild_only_on_change(gl):
    volume = Volume(np.random.default_rng(0).integers(0, 255, (8, 8, 8), dtype=np.uint8))
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (1, 0, 0), 0.5)])
    camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 1.2)
    s = RenderSettings(shading="none", classification="preint", samples=64)

    def counts():
        return gl.stats["volume_uploads"], gl.stats["preint_builds"]

    gl.render(volume, tf, camera, (8, 8), s)
    start = counts()
    gl.render(volume, tf, camera, (8, 8), s)
    gl.render(volume, tf, Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (1, 0, 0), 1.0), (12, 8), s)
    assert counts() == start  # new camera and size: nothing rebuilt
    edited = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (0, 1, 0), 0.5)])
    before = gl.render(volume, tf, camera, (8, 8), s)
    after = gl.render(volume, edited, camera, (8, 8), s)
    assert counts() == (start[0], start[1] + 1) and not np.array_equal(before, after)
    gl.render(volume, edited, camera, (8, 8), s.replace(samples=128))  # new step: new table
    assert counts() == (start[0], start[1] + 2)
    volume.data[:] = 0
    volume.mark_changed()
    gl.render(volume, edited, camera, (8, 8), s.replace(samples=128))
    assert counts() == (start[0] + 1, start[1] + 2)


def test_uint16_and_float_volumes_use_their_window(gl):
    base = np.random.default_rng(5).random((8, 8, 8))
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (1, 0.5, 0), 0.5)])
    camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 1.2)
    s = RenderSettings(shading="none", rays=1, samples=128, jitter=False)
    images = [gl.render(Volume((base * 4095).astype(np.uint16), window=(0, 4095)), tf, camera, (12, 12), s),
              gl.render(Volume((base * 1000 - 500).astype(np.float32), window=(-500, 500)), tf, camera, (12, 12), s)]
    ref = render_reference(Volume(base.astype(np.float32), window=(0, 1)), tf, camera, (12, 12))
    for img in images:
        assert rmse(img, ref) < 3e-3


# -- empty-space skipping -----------------------------------------------------------------------
@pytest.mark.parametrize("classification", ["post", "preint", "preint-approx"])
@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_empty_space_skipping_changes_no_pixel(gl, classification, compositing):
    for name in SCENE_NAMES:
        for kw in ({"rays": 1}, {"rays": 4, "jitter": True, "coherence": True}):
            off = render(gl, name, classification=classification, compositing=compositing, samples=256,
                         empty_skipping=False, **kw)
            on = render(gl, name, classification=classification, compositing=compositing, samples=256,
                        empty_skipping=True, **kw)
            assert np.abs(off - on).max() < 1e-5


def test_occupancy_marks_only_bricks_the_tf_can_see():
    from core.occupancy import brick_ranges, occupancy

    data = np.zeros((16, 16, 24), np.uint8)
    data[2, 3, 20] = 200  # one bright voxel inside brick (0, 0, 2), beyond the apron of brick 1
    lo, hi = brick_ranges(data, 8)
    assert lo.shape == (2, 2, 3) and hi[0, 0, 2] == 200 and hi[0, 0, 1] == 0
    data[2, 3, 16] = 100  # first voxel of brick 2 is in brick 1's apron
    lo, hi = brick_ranges(data, 8)
    assert hi[0, 0, 1] == 100
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(0.5, (1, 1, 1), 0.0),
                           ControlPoint(0.7, (1, 1, 1), 0.5)])
    grid = occupancy(lo, hi, (0, 255), tf.table(256, 0.01)[:, 3])
    assert grid[0, 0, 2] == 255 and grid[0, 0, 1] == 0 and grid.sum() == 255


def test_camera_inside_and_depth_agree_with_skipping(gl):
    volume, tf, _ = scene("sphere-sharp-ortho")
    camera = Camera.perspective((0.5, 0.5, 0.5), (0.9, 0.7, 0.4), (0, 0, 1), 80)
    depth = np.full((20, 20), 0.999, np.float32)
    for d in (None, depth):
        a, b = (gl.render(volume, tf, camera, (20, 20), RenderSettings(shading="none", samples=300, empty_skipping=skip), depth=d)
                for skip in (False, True))
        assert np.abs(a - b).max() < 1e-5 and a[..., 3].max() > 0.1


def test_a_window_per_render_equals_the_volume_window(gl):
    data = np.random.default_rng(9).integers(0, 4000, (10, 10, 10), dtype=np.uint16)
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(1.0, (1, 0.3, 0), 0.6)])
    camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 1.2)
    shared = Volume(data)
    for window in ((0, 4000), (1000, 2000)):
        own = gl.render(Volume(data, window=window), tf, camera, (12, 12), RenderSettings(shading="none", samples=128))
        np.testing.assert_array_equal(gl.render(shared, tf, camera, (12, 12), RenderSettings(shading="none", samples=128),
                                                window=window), own)
    with pytest.raises(SettingsError, match="low < high"):
        gl.render(shared, tf, camera, (12, 12), window=(5, 5))


def test_signed_ct_renders_as_its_float_values(gl):
    rng = np.random.default_rng(4)
    hu = rng.integers(-1024, 3071, (10, 10, 10)).astype(np.int16)
    from core.io._common import to_supported

    stored, extra = to_supported("ct", hu)
    ct = Volume(stored, window=(-200, 1200), value_offset=extra["value_offset"])
    reference_volume = Volume(hu.astype(np.float32), window=(-200, 1200))
    tf = TransferFunction([ControlPoint(0.2, (1, 1, 1), 0.0), ControlPoint(0.8, (1, 0.5, 0.2), 0.7)])
    camera = Camera.orthographic((0.5, 0.5, 2), (0.5, 0.5, 0.5), (0, 1, 0), 1.2)
    s = RenderSettings(shading="none", rays=1, samples=128, jitter=False)
    a, b = gl.render(ct, tf, camera, (12, 12), s), gl.render(reference_volume, tf, camera, (12, 12), s)
    assert np.abs(a - b).max() < 2e-3 and a[..., 3].max() > 0.1  # 16-bit normalised vs float texels
