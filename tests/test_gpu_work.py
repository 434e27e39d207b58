"""The features that remove work do remove it: the bench's COUNT_WORK build of the ray caster
(core/bench/instrumentation.py) writes per-pixel counters (volume fetches, fetches of ray 0,
segments, empty bricks jumped), read back here, next to the production images they must leave
unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bench.instrumentation import FETCHES, JUMPS, RAY0_FETCHES, SEGMENTS, work_counts
from core.request import make_request

SIZE = (24, 24)


def sparse_scene():
    """One bright block in a corner of an otherwise empty 32^3 volume."""
    data = np.zeros((32, 32, 32), np.uint8)
    data[20:28, 4:12, 20:28] = 220
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), ControlPoint(0.5, (1, 1, 1), 0.0),
                           ControlPoint(1.0, (1, 0.6, 0.2), 0.6)])
    camera = Camera.perspective((1.8, -1.3, 1.4), (0.5, 0.5, 0.5), (0, 0, 1), 40)
    return Volume(data), tf, camera


@pytest.mark.parametrize("compositing", ["ftb", "btf"])
@pytest.mark.parametrize("classification", ["post", "preint"])
def test_empty_space_skipping_removes_fetches(gl, classification, compositing):
    volume, tf, camera = sparse_scene()
    base = RenderSettings(shading="none", classification=classification, compositing=compositing, rays=1, samples=256,
                          jitter=False, coherence=False, termination=1.0)
    counts, images = {}, {}
    for skip in (False, True):
        s = base.replace(empty_skipping=skip)
        counts[skip] = work_counts(gl, make_request(volume, tf, camera, s), SIZE)
        images[skip] = gl.render(volume, tf, camera, SIZE, s)
    off, on = counts[False], counts[True]
    assert images[True][..., 3].max() > 0.3  # the block is in view
    assert np.abs(images[True] - images[False]).max() < 1e-5
    assert off[..., JUMPS].sum() == 0 and on[..., JUMPS].sum() > 0
    # most of the volume is empty: far fewer fetches and segments, never more in any pixel
    assert on[..., FETCHES].sum() < 0.5 * off[..., FETCHES].sum()
    assert on[..., SEGMENTS].sum() < 0.5 * off[..., SEGMENTS].sum()
    assert (on[..., FETCHES] <= off[..., FETCHES]).all()


# unjittered rays behind an empty ray 0 are not cast at all; jittered ones are (they may graze
# an edge ray 0 missed) and save only where ray 0 hit, by marching its extent alone
@pytest.mark.parametrize("jitter, at_most", [(False, 0.5), (True, 0.9)])
def test_coherence_removes_fetches_of_rays_after_the_first(gl, jitter, at_most):
    volume, tf, camera = sparse_scene()
    base = RenderSettings(shading="none", rays=4, samples=512, jitter=jitter, empty_skipping=False, termination=1.0)
    off = work_counts(gl, make_request(volume, tf, camera, base.replace(coherence=False)), SIZE)
    on = work_counts(gl, make_request(volume, tf, camera, base.replace(coherence=True)), SIZE)
    np.testing.assert_array_equal(on[..., RAY0_FETCHES], off[..., RAY0_FETCHES])  # ray 0 is untouched
    later_off = off[..., FETCHES] - off[..., RAY0_FETCHES]
    later_on = on[..., FETCHES] - on[..., RAY0_FETCHES]
    assert later_off.sum() > 0
    assert later_on.sum() < at_most * later_off.sum()
    assert (later_on <= later_off).all()
    if not jitter:  # rays on one line: the same image (jittered rays that cross the block's hard
        # edge more deeply than ray 0 are cut short: test_core_render bounds that on smooth data)
        images = [gl.render(volume, tf, camera, SIZE, base.replace(coherence=c)) for c in (False, True)]
        assert np.abs(images[0] - images[1]).max() < 2e-3


def test_counters_count_what_one_ray_does(gl):
    """One unjittered ray of n segments fetches n + 1 times and classifies n segments."""
    volume, tf, camera = sparse_scene()
    s = RenderSettings(shading="none", rays=1, samples=64, jitter=False, coherence=False, empty_skipping=False, termination=1.0)
    counts = work_counts(gl, make_request(volume, tf, camera, s), SIZE)
    hit = counts[..., SEGMENTS] > 0
    assert hit.any() and not hit.all()  # some pixels miss the box
    np.testing.assert_array_equal(counts[..., FETCHES][hit], counts[..., SEGMENTS][hit] + 1)
    np.testing.assert_array_equal(counts[..., FETCHES], counts[..., RAY0_FETCHES])
    assert counts[..., SEGMENTS].max() <= 64 + 2


@pytest.mark.parametrize("compositing", ["ftb", "btf"])
def test_free_bricks_are_jumped_without_a_fetch(gl, compositing):
    """Rays that meet only free bricks fetch once (front to back: at their entry) and jump
    brick after brick; with one fetch and one segment per empty brick they fetched more."""
    data = np.zeros((64, 64, 64), np.uint8)
    data[48:56, 48:56, 48:56] = 220  # a block in one corner: most bricks are free
    volume, tf, camera = Volume(data), sparse_scene()[1], Camera.perspective((2.2, 1.6, -1.2), (0.5, 0.5, 0.5),
                                                                             (0, 0, 1), 40)
    s = RenderSettings(shading="none", compositing=compositing, rays=1, samples=512, jitter=False, coherence=False, termination=1.0)
    on = work_counts(gl, make_request(volume, tf, camera, s), SIZE)
    off = work_counts(gl, make_request(volume, tf, camera, s.replace(empty_skipping=False)), SIZE)
    image = gl.render(volume, tf, camera, SIZE, s)
    np.testing.assert_array_equal(image, gl.render(volume, tf, camera, SIZE, s.replace(empty_skipping=False)))
    assert image[..., 3].max() > 0.3  # the block is in view
    # rays that cross the box, see nothing and classify no segment: with a segment per empty
    # brick left (the rule before free bricks), only rays inside one brick could
    free = (off[..., FETCHES] > 0) & (image[..., 3] == 0) & (on[..., SEGMENTS] == 0)
    assert free.sum() > 0.2 * free.size
    assert on[..., JUMPS][free].mean() >= 2  # several free bricks jumped a ray
    assert (on[..., FETCHES][free] <= 1).all() and off[..., FETCHES][free].mean() > 20
