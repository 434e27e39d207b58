"""Multi-channel volumes: the model (core.volume, core.channels), the float64 reference of the
mixture, the ray caster against it, and the request's refusals."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scenes import perspective_oblique, rmse, settings, sharp_tf, smooth_tf

from core import SettingsError, Volume
from core.builtin import builtin_volume
from core.channels import ChannelStyle, combine_segments
from core.cuts import ClipPlane, CutBox, Cuts
from core.errors import VolRayWarning, VolumeFormatError
from core.lighting import Light, Shading
from core.reference import preintegrated_segments, render_reference, render_segments
from core.request import make_request
from core.transfer import ControlPoint, TransferFunction
from core.volume import Channel

SIZE = (28, 28)
SAMPLES = 96


def field() -> Volume:
    return builtin_volume("marschner-lobb", dims=(24, 24, 24))


def two_channels() -> Volume:
    """The Marschner-Lobb field and its mirror image, on one grid."""
    data = field().data
    return Volume(np.stack([data, np.ascontiguousarray(data[::-1])], axis=-1), window=(0.0, 1.0),
                  channels=(Channel("ml", (0.0, 1.0), (1.0, 0.0, 0.0)), Channel("mirror", (0.0, 1.0))))


def styled(volume: Volume, *styles: ChannelStyle) -> tuple[ChannelStyle, ...]:
    """The styles with their windows resolved, as make_request carries them to the reference."""
    return make_request(volume, None, perspective_oblique(), settings(), channels=styles).channels


# -- the model ---------------------------------------------------------------------------------
def test_a_volume_holds_its_channels_with_names_windows_and_colours():
    volume = two_channels()
    assert volume.channel_count == 2 and volume.dims == (24, 24, 24)
    assert [c.name for c in volume.channels] == ["ml", "mirror"]
    assert volume.channels[0].color == (1.0, 0.0, 0.0) and volume.channels[1].color is None
    assert volume.window == volume.channels[0].window
    np.testing.assert_array_equal(volume.channel_data(1), volume.data[::-1, :, :, 0])
    single = field()
    assert single.channel_count == 1 and single.channels[0].window == single.window
    assert single.channel_data(0) is single.data


def test_each_channel_is_windowed_by_its_own_values():
    data = np.zeros((4, 4, 4, 3), dtype=np.float32)
    data[..., 1] = np.linspace(-5, 5, 64).reshape(4, 4, 4)
    data[..., 2] = 7.0
    volume = Volume(data)
    assert volume.channels[1].window == (-5.0, 5.0)
    assert volume.channels[2].window == (6.5, 7.5)  # constant: a unit window around it
    assert [c.name for c in volume.channels] == ["channel 1", "channel 2", "channel 3"]


def test_a_volume_refuses_more_than_eight_channels_or_mismatched_ones():
    with pytest.raises(VolumeFormatError, match="1..8 channels"):
        Volume(np.zeros((2, 2, 2, 9), dtype=np.uint8))
    with pytest.raises(VolumeFormatError, match="as many"):
        Volume(np.zeros((2, 2, 2, 2), dtype=np.uint8), channels=(Channel("one"),))
    with pytest.raises(VolumeFormatError, match="colour"):
        Volume(np.zeros((2, 2, 2, 2), dtype=np.uint8), channels=(Channel("a", color=(2, 0, 0)), Channel("b")))


def test_combined_segments_are_exact_for_media_mixed_in_constant_shares():
    """Two media of constant colours whose extinctions keep one ratio along the segment: the
    combination of their own pre-integrated segments is the mixture's segment."""
    red = TransferFunction([ControlPoint(0, (1, 0, 0), 0.1), ControlPoint(1, (1, 0, 0), 0.9)])
    blue = TransferFunction([ControlPoint(0, (0, 0, 1), 0.1), ControlPoint(1, (0, 0, 1), 0.9)])
    sf, sb, length = np.array([0.2]), np.array([0.8]), np.array([0.7])
    own = np.stack([preintegrated_segments(tf, 0.1, sf, sb, length, 4096) for tf in (red, blue)], axis=-2)
    mixed = combine_segments(own, np.array([1.0, 1.0]), np.zeros(2))[0]
    alpha = 1.0 - np.prod(1.0 - own[0, :, 3])
    assert mixed[3] == pytest.approx(alpha, abs=1e-12)
    # equal extinctions: each channel carries half the light
    np.testing.assert_allclose(mixed[:3], [alpha / 2, 0.0, alpha / 2], rtol=1e-9, atol=1e-12)


# -- the float64 reference ---------------------------------------------------------------------
def test_a_mixture_with_one_shown_channel_is_that_channel_alone():
    volume = two_channels()
    camera = perspective_oblique()
    alone = render_reference(volume.channel_volume(0), smooth_tf(), camera, SIZE)
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), visible=False))
    np.testing.assert_allclose(render_reference(volume, None, camera, SIZE, channels=styles), alone, atol=1e-12)


def test_two_media_of_half_weight_are_one_at_full_weight():
    volume = field()
    double = Volume(np.repeat(volume.data[..., None], 2, axis=-1), window=volume.window)
    camera = perspective_oblique()
    styles = styled(double, ChannelStyle(smooth_tf(), weight=0.5), ChannelStyle(smooth_tf(), weight=0.5))
    np.testing.assert_allclose(render_reference(double, None, camera, SIZE, channels=styles),
                               render_reference(volume, smooth_tf(), camera, SIZE), atol=1e-12)
    np.testing.assert_allclose(render_segments(double, None, camera, SIZE, 64, channels=styles),
                               render_segments(volume, smooth_tf(), camera, SIZE, 64), atol=1e-12)


def test_an_additive_channel_adds_light_and_no_opacity():
    volume = two_channels()
    camera = perspective_oblique()
    media = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), visible=False))
    glowing = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), blend="additive"))
    plain = render_reference(volume, None, camera, SIZE, channels=media)
    lit = render_reference(volume, None, camera, SIZE, channels=glowing)
    np.testing.assert_allclose(lit[..., 3], plain[..., 3], atol=1e-4)  # (each converged on its own)
    assert (lit[..., :3] >= plain[..., :3] - 1e-4).all() and (lit[..., :3] - plain[..., :3]).max() > 0.05


# -- the ray caster ----------------------------------------------------------------------------
def one_channel_error(gl, volume: Volume, tf: TransferFunction, classification: str) -> float:
    camera = perspective_oblique()
    image = gl.render(volume, tf, camera, SIZE, settings(samples=SAMPLES, classification=classification))
    return rmse(image, render_reference(volume, tf, camera, SIZE))


@pytest.mark.parametrize("classification", ["preint", "post", "preint-approx"])
def test_two_channels_match_the_reference_as_closely_as_one(gl, classification):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), weight=0.7))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, classification=classification),
                      channels=styles)
    error = rmse(image, render_reference(volume, None, camera, SIZE, channels=styles))
    alone = max(one_channel_error(gl, volume.channel_volume(0), smooth_tf(), classification),
                one_channel_error(gl, volume.channel_volume(1), sharp_tf(), classification))
    assert error <= 1.2 * alone, (error, alone)


@pytest.mark.parametrize("blend", ["additive", "mip"])
def test_the_other_blends_match_the_reference(gl, blend):
    volume = two_channels()
    camera = perspective_oblique()
    # a projection's colour at a sharp TF's peak converges slowly in the reference: mip is smooth
    second = smooth_tf() if blend == "mip" else sharp_tf()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(second, blend=blend))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles)
    reference = render_reference(volume, None, camera, SIZE, channels=styles)
    without = render_reference(volume, None, camera, SIZE, channels=styled(
        volume, ChannelStyle(smooth_tf()), ChannelStyle(second, visible=False)))
    error = rmse(image, reference)
    # the channel with that blend alone: the one-channel error of the blend
    alone = styled(volume, ChannelStyle(smooth_tf(), visible=False), ChannelStyle(second, blend=blend))
    alone_error = rmse(gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=alone),
                       render_reference(volume, None, camera, SIZE, channels=alone))
    assert error <= 1.2 * max(alone_error, one_channel_error(gl, volume.channel_volume(0), smooth_tf(), "preint"))
    assert error < 0.2 * rmse(without, reference), (error, rmse(without, reference))


def test_a_hidden_channel_leaves_the_image_of_the_other(gl):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), visible=False))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles)
    alone = gl.render(volume.channel_volume(0), smooth_tf(), camera, SIZE, settings(samples=SAMPLES))
    np.testing.assert_allclose(image, alone, atol=2e-5)


def test_skipping_empty_bricks_leaves_a_multi_channel_image(gl):
    data = np.zeros((32, 32, 32, 3), dtype=np.float32)
    data[4:12, 4:12, 4:12, 0] = 1.0
    data[18:28, 18:28, 18:28, 2] = 1.0
    volume = Volume(data, window=(0.0, 1.0))
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(0.2, (1, 0.5, 0.2), 0.0),
                           ControlPoint(0.6, (1, 0.5, 0.2), 0.6), ControlPoint(1.0, (0.2, 0.5, 1), 0.6)])
    camera = perspective_oblique()
    skipped = gl.render(volume, tf, camera, SIZE, settings(samples=SAMPLES, empty_skipping=True))
    marched = gl.render(volume, tf, camera, SIZE, settings(samples=SAMPLES, empty_skipping=False))
    np.testing.assert_array_equal(skipped, marched)
    assert skipped[..., 3].max() > 0.5
    # and it skips: bricks empty in every shown channel are jumped, far fewer fetches
    from core.bench.instrumentation import FETCHES, JUMPS, work_counts

    counts = {skip: work_counts(gl, make_request(volume, tf, camera, settings(samples=SAMPLES, empty_skipping=skip)),
                                SIZE) for skip in (False, True)}
    assert counts[True][..., JUMPS].sum() > 0
    assert counts[True][..., FETCHES].sum() < 0.5 * counts[False][..., FETCHES].sum()


def test_one_channel_with_a_channel_style_and_skipping_is_the_plain_volume(gl):
    """A one-channel volume given as channel styles (a label map of one visible label, a script)
    renders with empty-space skipping as the plain volume does."""
    volume = field()
    camera = perspective_oblique()
    styled_image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, empty_skipping=True),
                             channels=(ChannelStyle(smooth_tf()),))
    plain = gl.render(volume, smooth_tf(), camera, SIZE, settings(samples=SAMPLES, empty_skipping=True))
    np.testing.assert_allclose(styled_image, plain, atol=2e-5)
    assert plain[..., 3].max() > 0.1


# -- lit channels ------------------------------------------------------------------------------
PHONG = Shading(model="phong")


def one_channel_lit_error(gl, volume: Volume, tf: TransferFunction, classification: str) -> float:
    camera = perspective_oblique()
    image = gl.render(volume, tf, camera, SIZE, settings(samples=SAMPLES, classification=classification),
                      shading=PHONG)
    return rmse(image, render_reference(volume, tf, camera, SIZE, shading=PHONG))


@pytest.mark.parametrize("classification", ["preint", "post"])
def test_two_lit_channels_match_the_reference_as_closely_as_one(gl, classification):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), weight=0.7))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, classification=classification),
                      channels=styles, shading=PHONG)
    reference = render_reference(volume, None, camera, SIZE, channels=styles, shading=PHONG)
    error = rmse(image, reference)
    alone = max(one_channel_lit_error(gl, volume.channel_volume(0), smooth_tf(), classification),
                one_channel_lit_error(gl, volume.channel_volume(1), sharp_tf(), classification))
    assert error <= 1.2 * alone, (error, alone)
    # the lighting shows: the unlit reference is far from the lit one
    assert rmse(render_reference(volume, None, camera, SIZE, channels=styles), reference) > 5 * error


@pytest.mark.parametrize("classification, shading", [
    ("preint", Shading(model="gooch", gradient_opacity=0.5, lights=(Light("point", (2.0, 2.0, 2.0)), Light()))),
    ("post", PHONG)])
def test_lit_channels_are_the_shaders_scheme(gl, classification, shading):
    volume = two_channels()
    camera = perspective_oblique()
    # smooth TFs: a sharp one's table steps alone are 2e-3 from the float64 scheme, lit or not
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(smooth_tf(), blend="additive"))
    image = gl.render(volume, None, camera, (20, 20), settings(samples=64, classification=classification),
                      channels=styles, shading=shading)
    expected = render_segments(volume, None, camera, (20, 20), 64, classification, shading, channels=styles)
    assert rmse(image, expected) < 5e-4
    assert rmse(render_segments(volume, None, camera, (20, 20), 64, classification, channels=styles),
                expected) > 0.05  # the lighting shows


def test_a_lit_channel_of_constant_zero_leaves_the_lit_image_of_the_other(gl):
    data = field().data
    volume = Volume(np.stack([data, np.zeros_like(data)], axis=-1), window=(0.0, 1.0),
                    channels=(Channel("ml", (0.0, 1.0)), Channel("zero", (0.0, 1.0))))
    camera = perspective_oblique()
    # the zero channel's TF is clear at s = 0: it adds neither light nor extinction
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf()))
    lit = settings(samples=SAMPLES, shading="phong")
    image = gl.render(volume, None, camera, SIZE, lit, channels=styles)
    alone = gl.render(volume.channel_volume(0), smooth_tf(), camera, SIZE, lit)
    assert alone[..., 3].max() > 0.5
    np.testing.assert_allclose(image, alone, atol=2e-4)


def test_a_lit_additive_channel_matches_the_reference(gl):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), blend="additive"))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles, shading=PHONG)
    error = rmse(image, render_reference(volume, None, camera, SIZE, channels=styles, shading=PHONG))
    alone = max(one_channel_lit_error(gl, volume.channel_volume(0), smooth_tf(), "preint"),
                one_channel_lit_error(gl, volume.channel_volume(1), sharp_tf(), "preint"))
    assert error <= 1.2 * alone, (error, alone)


# -- the request -------------------------------------------------------------------------------
def test_a_multi_channel_request_styles_each_channel_and_is_lit_by_the_settings():
    volume = two_channels()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        request = make_request(volume, smooth_tf(), perspective_oblique())
    assert not any(issubclass(w.category, VolRayWarning) for w in caught)
    assert request.shading is not None and request.shading.model == "phong" and len(request.channels) == 2
    assert make_request(volume, smooth_tf(), perspective_oblique(), settings()).shading is None
    assert make_request(volume, smooth_tf(), perspective_oblique(), shading=PHONG).shading == PHONG
    assert [s.window for s in request.channels] == [c.window for c in volume.channels]
    assert make_request(field(), smooth_tf(), perspective_oblique()).channels == ()


@pytest.mark.parametrize("change, message", [
    ({"filter": "cubic"}, "trilinear only"), ({"compositing": "iso"}, "ftb, btf or mip"),
    ({"opacity": "taylor"}, "exp only")])
def test_a_multi_channel_request_refuses_what_it_cannot_render(change, message):
    with pytest.raises(SettingsError, match=message):
        make_request(two_channels(), smooth_tf(), perspective_oblique(), settings(**change))


def test_channel_styles_must_match_the_volume():
    volume = two_channels()
    camera = perspective_oblique()
    with pytest.raises(SettingsError, match="2 channel"):
        make_request(volume, None, camera, settings(), channels=[ChannelStyle(smooth_tf())])
    with pytest.raises(SettingsError, match="no channel is visible"):
        make_request(volume, None, camera, settings(), channels=[ChannelStyle(smooth_tf(), visible=False)] * 2)
    with pytest.raises(SettingsError, match="mirror: blend"):
        make_request(volume, None, camera, settings(), channels=[ChannelStyle(smooth_tf()),
                                                                 ChannelStyle(smooth_tf(), blend="over")])
    with pytest.raises(SettingsError, match="mirror: weight"):
        make_request(volume, None, camera, settings(), channels=[ChannelStyle(smooth_tf()),
                                                                 ChannelStyle(smooth_tf(), weight=-1)])


def test_channels_share_one_fetch_a_sample(gl):
    """The counted work of a 4-channel frame (core/bench/instrumentation.py): one fetch of the
    4-component texture per sample and one segment per step, as one channel; only the tables
    read grow with the channels."""
    from core.bench.instrumentation import FETCHES, SEGMENTS, work_counts

    single = field()
    four = Volume(np.repeat(single.data[..., None], 4, axis=-1), window=single.window)
    camera = perspective_oblique()
    plain = settings(samples=SAMPLES, empty_skipping=False)
    one = work_counts(gl, make_request(single, smooth_tf(), camera, plain), SIZE)
    many = work_counts(gl, make_request(four, smooth_tf(), camera, plain), SIZE)
    assert one[..., FETCHES].sum() > 0
    np.testing.assert_array_equal(many[..., FETCHES], one[..., FETCHES])
    np.testing.assert_array_equal(many[..., SEGMENTS], one[..., SEGMENTS])


def test_six_channels_take_two_textures_and_match_the_reference(gl):
    """Channels 5.. are a second texture's: each still counts (hiding the last changes the
    image), a mip channel among them included, and the frame converges as four do."""
    data = field().data
    fields = [data, data[::-1], data[:, ::-1], data[:, :, ::-1], data[::-1, ::-1], data[::-1, :, ::-1]]
    volume = Volume(np.ascontiguousarray(np.stack(fields, axis=-1)), window=(0.0, 1.0))
    camera = perspective_oblique()
    styles = styled(volume, *[ChannelStyle(smooth_tf(), weight=1.0 / 6) for _ in range(6)])
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles)
    assert gl.volumes.get(volume).upper is not None
    reference = render_reference(volume, None, camera, SIZE, channels=styles)
    alone = max(one_channel_error(gl, volume.channel_volume(i), smooth_tf(), "preint") for i in range(6))
    assert rmse(image, reference) <= 1.2 * alone, (rmse(image, reference), alone)
    # the last channel counts, as media and as a projection
    hidden = styles[:5] + (ChannelStyle(smooth_tf(), (0.0, 1.0), visible=False),)
    projected = styles[:5] + (ChannelStyle(sharp_tf(), (0.0, 1.0), blend="mip"),)
    for other in (hidden, projected):
        assert np.abs(gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=other) - image).max() > 0.02


# -- channels with cuts ------------------------------------------------------------------------
def plane_and_cutaway(cap: str = "none") -> Cuts:
    """A tilted clip plane and a central cutaway: rays keep up to two intervals, starting on
    either cut."""
    return Cuts(planes=(ClipPlane((0.45, 0.5, 0.5), (0.8, 0.3, -0.5), cap),),
                cutaways=(CutBox.from_corners((0.35, 0.35, 0.35), (0.75, 0.75, 0.75), cap),))


def octant(cap: str) -> Cuts:
    return Cuts(cutaways=(CutBox.from_corners((0.5, 0.5, 0.5), (1.0, 1.0, 1.0), cap),))


def test_a_cut_mixture_with_one_shown_channel_is_that_channel_alone_cut():
    """The reference's kept intervals, caps and discretisation of a mixture are the one
    channel's where only it is shown."""
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), visible=False))
    for cuts in (plane_and_cutaway(), octant("tf"), octant("grey")):
        alone = render_reference(volume.channel_volume(0), smooth_tf(), camera, SIZE, cuts=cuts)
        mixed = render_reference(volume, None, camera, SIZE, channels=styles, cuts=cuts)
        np.testing.assert_allclose(mixed, alone, atol=1e-12)
        np.testing.assert_allclose(render_segments(volume, None, camera, SIZE, 64, channels=styles, cuts=cuts),
                                   render_segments(volume.channel_volume(0), smooth_tf(), camera, SIZE, 64, cuts=cuts),
                                   atol=1e-12)


@pytest.mark.parametrize("classification", ["preint", "post"])
def test_two_channels_cut_by_a_tilted_plane_and_a_cutaway_match_the_reference_as_uncut(gl, classification):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), weight=0.7))
    error = {}
    for name, cuts in (("cut", plane_and_cutaway()), ("uncut", None)):
        image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, classification=classification),
                          channels=styles, cuts=cuts)
        error[name] = rmse(image, render_reference(volume, None, camera, SIZE, channels=styles, cuts=cuts))
    cut_reference = render_reference(volume, None, camera, SIZE, channels=styles, cuts=plane_and_cutaway())
    uncut_reference = render_reference(volume, None, camera, SIZE, channels=styles)
    assert rmse(cut_reference, uncut_reference) > 5 * error["cut"]  # the cuts show
    assert error["cut"] <= 1.2 * error["uncut"], error
    # the shader's own discretisation in float64 agrees closer still
    segments = render_segments(volume, None, camera, SIZE, SAMPLES, classification, channels=styles,
                               cuts=plane_and_cutaway())
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, classification=classification),
                      channels=styles, cuts=plane_and_cutaway())
    assert rmse(image, segments) < 2e-3


@pytest.mark.parametrize("cap", ["tf", "grey"])
def test_caps_of_a_mixture_match_the_reference(gl, cap):
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), weight=0.7))
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles, cuts=octant(cap))
    wanted = render_reference(volume, None, camera, SIZE, channels=styles, cuts=octant(cap))
    hollow = render_reference(volume, None, camera, SIZE, channels=styles, cuts=octant("none"))
    assert rmse(hollow, wanted) > 0.02  # the cap shows
    hollow_image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES), channels=styles,
                             cuts=octant("none"))
    assert rmse(image, wanted) <= 1.2 * rmse(hollow_image, hollow), (rmse(image, wanted), rmse(hollow_image, hollow))
    opaque = wanted[..., 3] > 1.0 - 1e-9
    assert opaque.sum() > 20 and np.all(image[opaque, 3] > 0.999)
    # the cap is the mixture's: hiding the second channel changes it
    first = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(sharp_tf(), visible=False))
    assert rmse(render_reference(volume, None, camera, SIZE, channels=first, cuts=octant(cap)), wanted) > 0.01


@pytest.mark.parametrize("compositing, blend", [("ftb", "mip"), ("mip", "media"), ("btf", "additive")])
def test_projections_and_the_other_blends_with_cuts_match_the_reference(gl, compositing, blend):
    """The mip channels' peaks are taken over what the cuts keep; a ray that keeps nothing has
    no projection."""
    volume = two_channels()
    camera = perspective_oblique()
    styles = styled(volume, ChannelStyle(smooth_tf()), ChannelStyle(smooth_tf(), blend=blend))
    cuts = plane_and_cutaway()
    image = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, compositing=compositing),
                      channels=styles, cuts=cuts)
    wanted = render_reference(volume, None, camera, SIZE, compositing=compositing, channels=styles, cuts=cuts)
    uncut = render_reference(volume, None, camera, SIZE, compositing=compositing, channels=styles)
    error = rmse(image, wanted)
    assert rmse(uncut, wanted) > 5 * error, (rmse(uncut, wanted), error)
    assert error < 3e-3
    nothing = Cuts(planes=(ClipPlane((0.5, 0.5, 0.5), (1.0, 0.0, 0.0)), ClipPlane((0.4, 0.5, 0.5), (-1.0, 0.0, 0.0))))
    empty = gl.render(volume, None, camera, SIZE, settings(samples=SAMPLES, compositing=compositing),
                      channels=styles, cuts=nothing)
    assert np.abs(empty).max() == 0.0
    assert np.abs(render_reference(volume, None, camera, SIZE, compositing=compositing, channels=styles,
                                   cuts=nothing)).max() == 0.0


def test_the_cli_cuts_a_multi_channel_volume(gl, tmp_path, capsys):
    from core.cli import main

    volume = two_channels()
    np.ascontiguousarray(volume.data).astype(np.float32).tofile(tmp_path / "two.raw")
    common = ["render", "--volume", str(tmp_path / "two.raw"), "--dims", "24", "24", "24", "--dtype", "float32",
              "--channels", "2", "--size", "20", "20", "--samples", "64", "--rays", "1", "--no-jitter",
              "--shading", "none"]
    assert main([*common, "--cutaway", "0.5", "0.5", "0.5", "1", "1", "1", "--cap", "tf",
                 "--out", str(tmp_path / "cut.npy")]) == 0
    assert "cuts: 1 cutaway (cap tf)" in capsys.readouterr().out
    assert main([*common, "--out", str(tmp_path / "whole.npy")]) == 0
    assert np.abs(np.load(tmp_path / "cut.npy") - np.load(tmp_path / "whole.npy")).max() > 0.1
