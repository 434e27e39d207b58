"""Bricked volumes of memory-mapped files without waiting for their pyramid (core.gpu.lod.LazyLevel):
a brick builds only the coarse voxels it reads, the values the eager build gives, kept in the
cache for the next run; a progressive pool's first frame shows previews and later frames the
built bricks; the close-up's crop matches the single texture of the same voxels."""

from __future__ import annotations

import numpy as np
import pytest

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bench.bricks import crop_check
from core.bricks import attach, pyramid_of
from core.gpu import Raycaster
from core.gpu.lod import LazyLevel, build_pyramid, downsample

SETTINGS = RenderSettings(shading="none", rays=1, samples=256, jitter=False, table_size=64)


def ripples(shape) -> np.ndarray:
    z, y, x = (np.linspace(0.0, 1.0, n)[tuple(slice(None) if i == a else None for i in range(3))]
               for a, n in enumerate(shape))
    ball = np.clip(1.3 - 2.2 * np.sqrt((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2), 0.0, 1.0)
    return (ball * (0.6 + 0.4 * np.sin(17 * x + 5 * y) * np.cos(13 * z)) * 65535).astype(np.uint16)


def mapped(tmp_path, data: np.ndarray) -> np.memmap:
    path = tmp_path / "vol.raw"
    data.tofile(path)
    return np.memmap(path, dtype=data.dtype, mode="r", shape=data.shape)


def tf() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0.2, 0.4, 1.0), 0.0), ControlPoint(0.3, (0.3, 0.6, 1.0), 0.0),
                             ControlPoint(1.0, (1.0, 0.6, 0.2), 0.9)])


def test_a_brick_builds_only_the_coarse_voxels_it_reads(tmp_path, monkeypatch):
    import core.gpu.lod as lod

    monkeypatch.setattr(lod, "_SLAB_BYTES", 150 * 130 * 4 * 8)  # the whole level 2 in several slabs
    data = ripples((70, 150, 130))
    source = mapped(tmp_path, data)
    pyramid = build_pyramid(source, "vol", cache=tmp_path / "cache")
    levels = [level.data for level in pyramid.levels]
    assert all(isinstance(level, LazyLevel) for level in levels[1:])
    assert not any(level.built.any() for level in levels[1:])  # nothing built up front
    brick = pyramid.brick(2, (1, 0, 0))
    assert 0 < levels[2].built.mean() < 0.5 and 0 < levels[1].built.mean() < 0.5
    exact = downsample(downsample(data, 1), 1)  # level by level, as the eager build
    np.testing.assert_array_equal(brick[1:19, 1:33, 1:2], exact[0:18, 0:32, 32:33])
    np.testing.assert_array_equal(np.asarray(levels[2]), exact)  # the whole level: the eager build's
    pyramid.save()
    again = build_pyramid(np.memmap(source.filename, dtype=data.dtype, mode="r", shape=data.shape), "vol",
                          cache=tmp_path / "cache")
    assert again.levels[2].data.built.all()  # the next run reads what was built
    np.testing.assert_array_equal(again.levels[2].data.store, exact)


def test_a_brick_is_cheap_once_the_voxels_beneath_it_are_there(tmp_path):
    """A progressive frame builds only such bricks: never a coarse one over unbuilt levels,
    which would read all the data beneath it."""
    data = ripples((70, 150, 130))
    pyramid = build_pyramid(mapped(tmp_path, data), "vol", cache=tmp_path / "cache")
    assert pyramid.is_cheap(0, (0, 0, 0)) and pyramid.is_cheap(1, (1, 1, 0))  # the data is there
    assert not pyramid.is_cheap(2, (0, 0, 0)) and not pyramid.is_cheap(3, (0, 0, 0))
    for y in range(3):
        for x in range(3):
            pyramid.brick(1, (x, y, 0))  # level 1 under level 2's brick (0, 0, 0) and its apron
    pyramid.brick(1, (0, 0, 1))
    assert pyramid.is_cheap(2, (0, 0, 0)) and not pyramid.is_built(2, (0, 0, 0))
    assert not pyramid.is_cheap(3, (0, 0, 0))


def test_a_preview_reads_the_nearest_voxels_without_building(tmp_path):
    data = ripples((70, 150, 130))
    pyramid = build_pyramid(mapped(tmp_path, data), "vol", cache=tmp_path / "cache")
    preview = pyramid.preview(2, (0, 1, 0))
    assert not pyramid.levels[2].data.built.any() and not pyramid.levels[1].data.built.any()
    np.testing.assert_array_equal(preview[1, 1, 1:33], data[2, 128 + 2, 2:130:4][:32])
    assert pyramid.previews_read == 1 and np.isnan(pyramid.ranges[2][0]).all()  # no range from a preview


def test_a_progressive_pool_shows_previews_first_then_the_built_bricks(tmp_path, gl_context):
    data = ripples((96, 160, 128))
    volume = Volume(mapped(tmp_path, data), name="vol")
    attach(volume, build_pyramid(volume.data, "vol", cache=tmp_path / "cache"))
    camera = Camera.perspective((1.6, -1.8, 1.3), (0.4, 0.5, 0.3), (0, 0, 1), 30)
    exact_rc = Raycaster(gl_context)
    rc = Raycaster(gl_context)
    try:
        rc.bricks.progressive = 0.0  # everything not built is a preview
        first = rc.render(volume, tf(), camera, (64, 64), SETTINGS)
        assert rc.last_bricks.previews > 0 and first[..., 3].max() > 0.3
        assert not any(level.data.built.any() for level in pyramid_of(volume).levels[1:])  # nothing built
        rc.bricks.progressive = 60.0
        frames, left = 0, []
        while frames < 8 and (not left or left[-1]):
            refined = rc.render(volume, tf(), camera, (64, 64), SETTINGS)
            left.append(rc.last_bricks.previews)
            frames += 1
        assert left[-1] == 0 and left == sorted(left, reverse=True)
        exact = exact_rc.render(volume, tf(), camera, (64, 64), SETTINGS)
        assert exact_rc.last_bricks.previews == 0
        # the same bricks in other slots of the atlas: texture coordinates round differently
        np.testing.assert_allclose(refined, exact, rtol=0, atol=1e-5)
        assert 0 < np.abs(first - exact).max() and np.sqrt(np.mean((first - exact) ** 2)) < 0.05
    finally:
        rc.release()
        exact_rc.release()


@pytest.mark.parametrize("lazy", [False, True])
def test_the_close_up_crop_matches_the_single_texture_of_its_voxels(tmp_path, gl_context, lazy):
    data = ripples((96, 192, 128))  # y the longest axis: the column keeps the box units
    volume = Volume(mapped(tmp_path, data) if lazy else data, name="vol")
    attach(volume, build_pyramid(volume.data, "vol", cache=tmp_path / "cache"))
    rc = Raycaster(gl_context)
    try:
        error, image, reference, levels = crop_check(rc, volume, tf(), SETTINGS.replace(samples=400), (48, 48),
                                                     (60, 50), 16)
    finally:
        rc.release()
    assert reference[..., 3].mean() > 0.3 and 0 in levels
    assert error < 0.01


def test_a_ray_caster_that_drew_the_volume_whole_draws_its_lazy_pyramid_as_a_fresh_one(tmp_path, gl_context):
    """The single texture's skipping grid (per 8^3) and a lazy pyramid's (per brick: its level-0
    ranges start whole per 32^3) are told apart, not one reused for the other (which skipped
    nearly all of the volume)."""
    volume = Volume(mapped(tmp_path, ripples((96, 96, 96))), name="vol")
    camera = Camera.perspective((1.7, -1.0, 1.4), (0.5, 0.5, 0.5), (0, 0, 1), 32)
    used, fresh = Raycaster(gl_context), Raycaster(gl_context)
    try:
        whole = used.render(volume, tf(), camera, (48, 48), SETTINGS)
        attach(volume, build_pyramid(volume.data, "vol", cache=tmp_path / "cache"))
        again = used.render(volume, tf(), camera, (48, 48), SETTINGS)
        assert used.last_bricks is not None and whole[..., 3].max() > 0.5
        np.testing.assert_array_equal(again, fresh.render(volume, tf(), camera, (48, 48), SETTINGS))
    finally:
        used.release()
        fresh.release()
