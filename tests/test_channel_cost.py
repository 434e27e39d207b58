"""What a multi-channel frame costs per sample: only its shown channels are classified. Counted
work (the bench's COUNT_WORK builds) and the program of each set of shown channels; the images
of the frames whose shown channels are compiled in; the occupancy of a volume whose hidden
channel has data where its shown one is empty."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import perspective_oblique, settings

from core.bench.instrumentation import COUNT_TABLE_READS, FETCHES, SEGMENTS, TABLE_READS, work_counts
from core.channels import ChannelStyle
from core.gpu.raycaster import channel_defines
from core.gpu.tables import Classification
from core.occupancy import BRICK, FREE, VISIBLE
from core.request import make_request
from core.transfer import ControlPoint, TransferFunction
from core.volume import Volume

DIMS = 48
SIZE = (24, 24)
SAMPLES = 96
# (x, y, z) centres of the channels' blobs, in box units
CENTRES = ((0.3, 0.3, 0.5), (0.7, 0.3, 0.5), (0.3, 0.7, 0.5), (0.7, 0.7, 0.5))


def blob(centre: tuple[float, float, float]) -> np.ndarray:
    axis = (np.arange(DIMS) + 0.5) / DIMS
    z, y, x = np.meshgrid(axis, axis, axis, indexing="ij", sparse=True)
    cx, cy, cz = centre
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / (2 * 0.12**2)).astype(np.float32)


def four_blobs() -> Volume:
    return Volume(np.stack([blob(c) for c in CENTRES], axis=-1), window=(0.0, 1.0))


def one_blob() -> Volume:
    return Volume(blob(CENTRES[0]), window=(0.0, 1.0))


def glow() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (1.0, 0.5, 0.2), 0.0), ControlPoint(0.2, (1.0, 0.5, 0.2), 0.0),
                             ControlPoint(1.0, (1.0, 0.5, 0.2), 0.6)], name="glow")


def shown(*visible: bool) -> list[ChannelStyle]:
    return [ChannelStyle(glow(), visible=v) for v in visible]


def counts(gl, volume: Volume, channels, classification: str = "preint", **kw) -> np.ndarray:
    """Totals over the image of fetches, table reads and segments (skipping off unless kw)."""
    request = make_request(volume, None if channels else glow(), perspective_oblique(),
                           settings(classification=classification, samples=SAMPLES, **{"empty_skipping": False, **kw}),
                           channels=channels)
    work = work_counts(gl, request, SIZE, build=COUNT_TABLE_READS).sum(axis=(0, 1))
    return work[[FETCHES, TABLE_READS, SEGMENTS]]


@pytest.mark.parametrize("classification", ["post", "preint"])
def test_table_reads_grow_with_the_shown_channels_only(gl, classification):
    fetches, reads, segments = counts(gl, one_blob(), None, classification)
    assert segments > 0 and reads == segments
    for visible in [(True, True, True, True), (True, False, True, False), (True, False, False, False)]:
        many = counts(gl, four_blobs(), shown(*visible), classification)
        np.testing.assert_array_equal(many, [fetches, segments * sum(visible), segments], err_msg=str(visible))


def test_a_weightless_or_mip_channel_reads_no_table_per_segment(gl):
    _, reads, segments = counts(gl, four_blobs(), [ChannelStyle(glow()), ChannelStyle(glow(), weight=0.0),
                                                   ChannelStyle(glow(), blend="mip"), ChannelStyle(glow(), blend="additive")])
    assert reads == 2 * segments


def test_skipping_counts_the_one_channel_work_when_the_others_are_hidden(gl):
    alone = counts(gl, one_blob(), None, empty_skipping=True)
    hidden = counts(gl, four_blobs(), shown(True, False, False, False), empty_skipping=True)
    np.testing.assert_array_equal(hidden, alone)
    assert alone[0] < counts(gl, one_blob(), None)[0] / 2  # skipping does skip here


def test_hidden_channels_are_compiled_out_of_the_program():
    """A channel that emits nothing is not in the program (its bit is clear in EMITTING_CHANNELS),
    so a SIMD rasteriser reads no table for it under a lane mask either: the counted reads above
    cannot see masked work; the bench's channels section times it (a benchmark, not a test)."""
    styles = [ChannelStyle(glow(), visible=True), ChannelStyle(glow(), visible=False),
              ChannelStyle(glow(), weight=0.0), ChannelStyle(glow(), blend="additive"), ChannelStyle(glow(), blend="mip")]
    assert f"EMITTING_CHANNELS {0b01001}" in channel_defines(tuple(styles))
    assert f"EMITTING_CHANNELS {0b1111}" in channel_defines(tuple(shown(True, True, True, True)))


def test_frames_of_each_set_of_shown_channels_stay_themselves_as_channels_toggle(gl):
    """Each set of emitting channels is its own program: toggling channels back and forth gives
    each set's own image, and one shown channel of four is that channel alone."""
    volume, camera, frame_settings = four_blobs(), perspective_oblique(), settings(samples=SAMPLES)
    alone = gl.render(one_blob(), glow(), camera, SIZE, frame_settings)
    sets = [(True, True, True, True), (True, False, False, False), (True, False, True, False),
            (True, False, False, False), (True, True, True, True)]
    images = [gl.render(volume, None, camera, SIZE, frame_settings, channels=shown(*visible)) for visible in sets]
    np.testing.assert_allclose(images[1], alone, atol=2e-5)  # float32 channel tables: E, D
    np.testing.assert_array_equal(images[3], images[1])
    np.testing.assert_array_equal(images[4], images[0])
    assert np.abs(images[2] - images[1]).max() > 0.02 and np.abs(images[0] - images[2]).max() > 0.02


def test_a_hidden_channels_data_leaves_a_brick_free(gl):
    """The occupancy of two channels, the second hidden: bricks where only it has data are free."""
    data = np.zeros((DIMS, DIMS, DIMS, 2), dtype=np.float32)
    data[:BRICK, :BRICK, :BRICK, 0] = 1.0  # the shown channel: the first brick only
    data[..., 1] = 1.0  # the hidden one: everywhere
    volume = Volume(data, window=(0.0, 1.0))
    request = make_request(volume, None, perspective_oblique(), settings(), channels=shown(True, False))
    styles = request.channels
    uploaded = gl.volumes.get(volume)
    classifications = tuple(Classification(style.tf, style.tf.resolve_unit(volume.default_unit), request.step,
                                           request.settings) for style in styles)
    texture = gl.tables.channel_occupancy(classifications, (True, False), id(volume), uploaded,
                                          tuple(volume.to_stored(style.window) for style in styles))
    bricks = DIMS // BRICK
    levels = np.frombuffer(texture.read(), dtype=np.uint8).reshape(bricks, bricks, bricks, 2)[..., 0]
    assert levels[0, 0, 0] == VISIBLE
    assert (levels[3:, 3:, 3:] == FREE).all()  # beyond the first brick's apron and neighbours
