"""Bricked multi-resolution volumes (core/bricks.py, core/gpu/bricks.py, bricks.glsl): a volume
that fits renders bricked as the single texture does; a pool too small renders coarser levels
with a warning, never blank; OME-Zarr multiscales render from a folder and over HTTP; a volume
seen small loads few voxels; the page table points only at resident bricks."""

from __future__ import annotations

import functools
import http.server
import threading
import warnings

import numpy as np
import pytest

from core import Camera, ControlPoint, RenderSettings, TransferFunction, Volume
from core.bricks import BRICK_VOXELS, SLOT_VOXELS, Pyramid, attach, plan_frame, pyramid_of
from core.cli import main
from core.errors import VolRayWarning, VolumeFormatError
from core.gpu import Raycaster
from core.gpu.lod import build_pyramid, downsample
from core.gpu.tables import Classification
from core.gpu.target import target_bytes
from core.io import open_volume

SIZE = (64, 64)
SETTINGS = RenderSettings(shading="none", rays=1, samples=128, jitter=False, table_size=64)
KIB = 1 << 10


def field(shape=(64, 80, 96), dtype=np.uint16) -> np.ndarray:
    """A smooth blob with ripples (z, y, x), so that a coarser level differs visibly."""
    z, y, x = (np.arange(n) / (n - 1) for n in shape)
    z, y, x = z[:, None, None], y[None, :, None], x[None, None, :]
    values = np.exp(-((x - 0.5) ** 2 + (y - 0.45) ** 2 + (z - 0.55) ** 2) / 0.08) * (1 + 0.3 * np.sin(20 * x))
    top = np.iinfo(dtype).max if np.dtype(dtype).kind == "u" else 1.0
    return (values / values.max() * top).astype(dtype)


def scene(distance: float = 1.0):
    tf = TransferFunction([ControlPoint(0.0, (0.2, 0.4, 1.0), 0.0), ControlPoint(1.0, (1.0, 0.6, 0.2), 0.8)])
    centre = np.array((0.5, 0.42, 0.33))
    eye = centre + distance * np.array((1.4, -1.7, 1.0))
    return tf, Camera.perspective(eye, centre, (0, 0, 1), 35)


@pytest.fixture
def rc(gl_context):
    caster = Raycaster(gl_context)
    yield caster
    caster.release()
    assert gl_context.error == "GL_NO_ERROR"


def bricked_copy(volume: Volume) -> Volume:
    copy = Volume(volume.data, volume.spacing, volume.window, volume.name + " bricked")
    attach(copy, build_pyramid(copy.data, copy.name))
    return copy


def test_a_volume_that_fits_renders_bricked_as_the_single_texture(rc):
    volume = Volume(field(), name="blob")
    tf, camera = scene()
    single = rc.render(volume, tf, camera, SIZE, SETTINGS)
    own_error = np.abs(single - rc.render(volume, tf, camera, SIZE, SETTINGS.replace(samples=256))).max()
    bricked = bricked_copy(volume)
    rc.full_resolution = True
    full = rc.render(bricked, tf, camera, SIZE, SETTINGS)
    assert rc.last_bricks.plan.levels()[0] == 3 * 3 * 2  # every level-0 brick, through the page table
    assert np.abs(full - single).max() < 1e-5
    rc.full_resolution = False
    chosen = rc.render(bricked, tf, camera, SIZE, SETTINGS)
    assert rc.last_bricks.plan.levels().get(1, 0) > 0  # the far side's voxels are below a pixel
    assert single[..., 3].max() > 0.5
    # at the level the view asks for, within the single texture's own (sampling) error
    assert np.abs(chosen - single).max() < 2 * own_error
    assert np.sqrt(np.mean((chosen - single) ** 2)) < own_error


def test_a_lit_volume_renders_bricked_as_its_lit_texture(rc):
    """Lit bricked frames take the central differences of one voxel through the page table: the
    lit texture's interpolated differences of the same field (16-bit there)."""
    volume = Volume(field(), name="blob")
    tf, camera = scene()
    lit = SETTINGS.replace(shading="phong")
    single = rc.render(volume, tf, camera, SIZE, lit)
    own_error = np.abs(single - rc.render(volume, tf, camera, SIZE, lit.replace(samples=256))).max()
    bricked = bricked_copy(volume)
    rc.full_resolution = True
    image = rc.render(bricked, tf, camera, SIZE, lit)
    assert rc.last_bricks is not None and rc.last_bricks.plan.levels()[0] == 18
    assert not np.array_equal(image, rc.render(bricked, tf, camera, SIZE, SETTINGS))  # lit indeed
    assert np.sqrt(np.mean((image - single) ** 2)) < own_error / 4 and np.abs(image - single).max() < 0.02


def test_a_close_view_loads_level_0_and_a_far_one_coarser(rc):
    volume = bricked_copy(Volume(field(), name="blob"))
    tf, _ = scene()
    near = Camera.perspective((0.5, -0.25, 0.35), (0.5, 0.42, 0.33), (0, 0, 1), 35)
    rc.render(volume, tf, near, (128, 128), SETTINGS)
    assert min(rc.last_bricks.plan.levels()) == 0
    _, far = scene(distance=8.0)
    rc.render(volume, tf, far, (32, 32), SETTINGS)
    assert set(rc.last_bricks.plan.levels()) == {2}  # the one coarsest brick: it is all the view needs


def test_a_pool_too_small_renders_coarser_levels_and_says_so(gl_context):
    volume = bricked_copy(Volume(field(), name="blob"))
    tf, camera = scene()
    roomy = Raycaster(gl_context)
    tight = None
    try:
        roomy.full_resolution = True
        full = roomy.render(volume, tf, camera, SIZE, SETTINGS)
        # the frame's tables, target and page table, and three slots of bricks
        unit = tf.resolve_unit(volume.default_unit)
        reserve = (Classification(tf, unit, SETTINGS.step(volume.diagonal), SETTINGS).table_bytes(32)
                   + target_bytes(*SIZE) + int(np.prod(pyramid_of(volume).cells)) * 4)
        tight = Raycaster(gl_context, gpu_memory_budget=reserve + 3 * SLOT_VOXELS ** 3 * 2 + 1024,
                          full_resolution=True)
        with pytest.warns(VolRayWarning, match=r"blob bricked: the view needs at least \d+ bricks, the GPU brick pool "
                                               r"holds [1-9] .*rendering coarser levels"):
            coarse = tight.render(volume, tf, camera, SIZE, SETTINGS)
        frame = tight.last_bricks
        assert frame.slots == 3 and frame.plan.coarsened and frame.plan.levels().get(0, 0) < 18
        assert coarse[..., 3].max() > 0.5  # never blank
        assert not np.array_equal(coarse, full)
        assert np.sqrt(np.mean((coarse - full) ** 2)) < 0.05
    finally:
        roomy.release()
        if tight is not None:
            tight.release()


def test_without_downsampling_a_pool_too_small_raises(gl_context):
    from core.errors import GpuError

    volume = bricked_copy(Volume(field(), name="blob"))
    tf, camera = scene()
    strict = Raycaster(gl_context, gpu_memory_budget=500 * KIB, downsample=False, full_resolution=True)
    try:
        with pytest.raises(GpuError, match=r"brick pool holds 3 \(.*500.00 KiB.*\) and downsampling is off"):
            strict.render(volume, tf, camera, SIZE, SETTINGS)
    finally:
        strict.release()


def test_the_page_table_points_only_at_resident_bricks(rc):
    volume = bricked_copy(Volume(field(), name="blob"))
    pyramid = pyramid_of(volume)
    tf, camera = scene()
    near = Camera.perspective((0.2, -0.2, 0.3), (0.3, 0.3, 0.3), (0, 0, 1), 35)
    for view in (camera, near, camera):
        rc.render(volume, tf, view, SIZE, SETTINGS)
        pool = rc.bricks
        page = np.frombuffer(pool.page_table.read(), np.float32).reshape(*pyramid.cells[::-1], 4)
        by_slot = {pool.slot_index(slot): key for key, slot in pool.resident.items()}
        for z, y, x in np.ndindex(page.shape[:3]):
            level = int(page[z, y, x, 3])
            brick = tuple(int(pyramid.levels[level].cell_bricks(a, n)[c])
                          for a, (n, c) in enumerate(zip(pyramid.cells, (x, y, z), strict=True)))
            # the bias maps the brick's first core voxel (edge brick * B) to its slot's texel 1
            texel = page[z, y, x, :3] * pool.atlas_size + np.array(brick) * BRICK_VOXELS - 1
            slot = tuple(int(v) for v in np.round(texel / SLOT_VOXELS))
            np.testing.assert_allclose(texel, np.array(slot) * SLOT_VOXELS, atol=1e-3)
            assert by_slot[slot] == (level, brick)  # a resident brick's slot (KeyError otherwise)
        # and the slot holds that brick's voxels
        level, brick = next(iter(pool.resident))
        x0, y0, z0 = pool.slot_origin(pool.resident[(level, brick)])
        atlas = np.frombuffer(pool.atlas.read(), np.uint16).reshape(*(n * SLOT_VOXELS for n in pool.grid[::-1]))
        np.testing.assert_array_equal(atlas[z0:z0 + SLOT_VOXELS, y0:y0 + SLOT_VOXELS, x0:x0 + SLOT_VOXELS],
                                      pyramid.brick(level, brick))


def test_a_volume_seen_small_loads_few_voxels_per_pixel(rc):
    """The voxels a frame loads follow its pixels: at one voxel a pixel, the P pixels a volume
    covers see about P^1.5 voxels; the levels chosen (voxels of half to one pixel) load at most
    2^3 times that, and a brick at least."""
    data = field((256, 256, 256), np.uint8)
    volume = bricked_copy(Volume(data, name="big"))
    tf, _ = scene()
    counts = []
    for distance in (6.0, 12.0):
        far = Camera.perspective(0.5 + distance * np.array((0.6, -0.7, 0.4)), (0.5, 0.5, 0.5), (0, 0, 1), 35)
        image = rc.render(volume, tf, far, (256, 256), SETTINGS)
        covered = int(np.count_nonzero(image[..., 3] > 0))
        loaded = rc.last_bricks.loaded_voxels
        assert covered > 500 and loaded <= max(8 * covered ** 1.5, BRICK_VOXELS ** 3)
        counts.append(loaded)
    assert counts[1] < counts[0] < data.size / 4  # farther, fewer; never the whole volume


def test_a_memory_mapped_raw_pyramid_is_built_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VOLRAY_CACHE", str(tmp_path / "cache"))
    data = field((40, 50, 70), np.uint16)
    path = tmp_path / "blob.raw"
    data.tofile(path)
    mapped = np.memmap(path, dtype=np.uint16, mode="r", shape=data.shape)
    first = build_pyramid(mapped, "blob")
    assert len(list((tmp_path / "cache").iterdir())) == 1
    np.testing.assert_array_equal(np.asarray(first.levels[1].data), downsample(data, 1))
    again = build_pyramid(mapped, "blob")  # read from the cache: the same levels and ranges
    np.testing.assert_array_equal(np.asarray(again.levels[2].data), np.asarray(first.levels[2].data))
    np.testing.assert_array_equal(again.ranges[0][1], first.ranges[0][1])
    brick = first.brick(0, (1, 0, 1))
    assert brick.shape == (SLOT_VOXELS,) * 3
    np.testing.assert_array_equal(brick[1:9, 1:-1, 1:-1],
                                  data[BRICK_VOXELS:40, 0:BRICK_VOXELS, BRICK_VOXELS:2 * BRICK_VOXELS])


def test_a_brick_carries_its_apron_clamped_to_the_edge():
    data = np.arange(40 * 36 * 33, dtype=np.float32).reshape(40, 36, 33)
    pyramid = build_pyramid(data, "ramp")
    brick = pyramid.brick(0, (1, 1, 0))  # x 32.., y 32.., z 0..
    np.testing.assert_array_equal(brick[1:33, 0:6, 0:2], data[0:32, 31:36, 31:33][:, np.r_[0:5, 4], :])
    assert np.all(brick[0] == brick[1])  # z -1 is z 0
    np.testing.assert_array_equal(brick[:, :, 2:], np.repeat(brick[:, :, 1:2], SLOT_VOXELS - 2, axis=2))


# -- OME-Zarr ------------------------------------------------------------------------------------
def write_ome_zarr(path, data: np.ndarray, spacing=(1.0, 1.0, 1.0), version: str = "0.4") -> None:
    """A multiscale of ``data`` (z, y, x) in levels halved by core.gpu.lod.downsample, each
    level's translation its first voxel's centre (the box filter's)."""
    zarr = pytest.importorskip("zarr")
    fmt = 2 if version == "0.4" else 3
    root = zarr.open_group(str(path), mode="w", zarr_format=fmt)
    datasets, level, k = [], data, 0
    sz, sy, sx = spacing[2], spacing[1], spacing[0]
    while True:
        array = root.create_array(str(k), shape=level.shape, dtype=level.dtype, chunks=(16, 16, 16))
        array[...] = level
        f = float(1 << k)
        datasets.append({"path": str(k), "coordinateTransformations": [
            {"type": "scale", "scale": [sz * f, sy * f, sx * f]},
            {"type": "translation", "translation": [sz * (f - 1) / 2, sy * (f - 1) / 2, sx * (f - 1) / 2]}]})
        if max(level.shape) <= BRICK_VOXELS:
            break
        level, k = downsample(level, 1), k + 1
    multiscale = {"version": version, "axes": [{"name": a, "type": "space"} for a in "zyx"], "datasets": datasets}
    if version == "0.4":
        root.attrs["multiscales"] = [multiscale]
    else:
        root.attrs["ome"] = {"version": version, "multiscales": [{k: v for k, v in multiscale.items()
                                                                   if k != "version"}]}


@pytest.mark.parametrize("version", ["0.4", "0.5"])
def test_an_ome_zarr_multiscale_renders_bricked(rc, tmp_path, version):
    data = field()
    store = tmp_path / "blob.zarr"
    write_ome_zarr(store, data, spacing=(1.0, 1.0, 2.0), version=version)
    volume = open_volume(store)
    pyramid = pyramid_of(volume)
    assert pyramid is not None and pyramid.dims == (96, 80, 64) and len(pyramid.levels) == 3
    assert all(level.offset == (0.0, 0.0, 0.0) for level in pyramid.levels)
    np.testing.assert_allclose(volume.extent, np.array([96, 80, 128]) / 128)
    tf, camera = scene()
    rc.full_resolution = True
    image = rc.render(volume, tf, camera, SIZE, SETTINGS)
    single = rc.render(Volume(data, (1.0, 1.0, 2.0), volume.window), tf, camera, SIZE, SETTINGS)
    assert single[..., 3].max() > 0.3
    assert np.abs(image - single).max() < 1e-5


def test_an_ome_zarr_with_other_axes_and_shifts(tmp_path):
    zarr = pytest.importorskip("zarr")
    root = zarr.open_group(str(tmp_path / "img.zarr"), mode="w", zarr_format=2)
    root.create_array("0", shape=(2, 1, 40, 40, 40), dtype="int16", chunks=(1, 1, 20, 20, 20))[...] = 7
    root.create_array("1", shape=(2, 1, 20, 20, 20), dtype="int16", chunks=(1, 1, 20, 20, 20))[...] = 7
    axes = [{"name": "t", "type": "time"}, {"name": "c", "type": "channel"}] + [{"name": a, "type": "space"}
                                                                                 for a in "zyx"]
    root.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
        {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 0.5, 0.5, 0.5]}]},
        {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1, 1, 1]}]}]}]
    with pytest.warns(VolRayWarning, match="index 0 of axes t"):
        volume = open_volume(tmp_path / "img.zarr")
    pyramid = pyramid_of(volume)
    assert pyramid.dtype == np.float32  # int16 read as float32 values
    assert pyramid.levels[1].offset == (-0.5, -0.5, -0.5)  # centres at 0: the edge half a voxel out
    assert float(pyramid.brick(1, (0, 0, 0)).max()) == 7.0
    root.attrs["multiscales"] = [{"version": "0.4", "axes": axes, "datasets": [
        {"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1, 1, 1]}]},
        {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 3, 3, 3]}]}]}]
    with pytest.raises(VolumeFormatError, match="powers of two"), warnings.catch_warnings():
        warnings.simplefilter("ignore", VolRayWarning)
        open_volume(tmp_path / "img.zarr")
    root.attrs["multiscales"] = []
    with pytest.raises(VolumeFormatError, match="img.zarr.*no OME-Zarr 'multiscales'"):
        open_volume(tmp_path / "img.zarr")


@pytest.fixture
def http_folder(tmp_path):
    handler = functools.partial(_QuietHandler, directory=str(tmp_path))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield tmp_path, f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def test_an_ome_zarr_renders_over_http(rc, http_folder):
    pytest.importorskip("aiohttp")
    folder, url = http_folder
    data = field()
    write_ome_zarr(folder / "blob.zarr", data)
    local = open_volume(folder / "blob.zarr")
    remote = open_volume(f"{url}/blob.zarr")
    assert pyramid_of(remote).dims == (96, 80, 64)
    tf, camera = scene()
    here = rc.render(local, tf, camera, SIZE, SETTINGS)
    there = rc.render(remote, tf, camera, SIZE, SETTINGS)
    assert pyramid_of(remote).bricks_read > 0
    np.testing.assert_array_equal(there, here)
    with pytest.raises(VolumeFormatError, match="nothing.zarr"):
        open_volume(f"{url}/nothing.zarr")


# -- planning and the command line ---------------------------------------------------------------
def test_the_plan_skips_bricks_the_transfer_function_leaves_empty():
    data = np.zeros((64, 64, 64), np.uint8)
    data[40:, 40:, 40:] = 200  # one corner of eight holds anything
    pyramid = build_pyramid(data, "corner")
    camera = Camera.perspective((0.5, -1.2, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), 60)
    plan = plan_frame(pyramid, camera, (512, 512), np.ones(3), 1e-3, 100, lambda lo, hi: hi > 100)
    assert plan.levels() == {1: 1, 0: 1}  # the coarse brick and the one visible full-resolution brick
    everything = plan_frame(pyramid, camera, (512, 512), np.ones(3), 1e-3, 100)
    assert everything.levels() == {1: 1, 0: 8}


def test_a_pyramid_refuses_levels_not_halved_by_powers_of_two():
    from core.bricks import Level

    with pytest.raises(VolumeFormatError, match="powers of two"):
        Pyramid([Level(np.zeros((4, 4, 4), np.uint8), (1.0, 1.0, 1.0)),
                 Level(np.zeros((2, 2, 2), np.uint8), (3.0, 3.0, 3.0))])


@pytest.mark.parametrize("option", ["--gpu-budget", "--host-budget"])
def test_bad_budgets_exit_2_naming_the_option(option, tmp_path, capsys):
    assert main(["render", "--volume", "builtin:sphere", option, "lots", "--out", str(tmp_path / "x.png")]) == 2
    assert option in capsys.readouterr().err


def test_bricked_a_volume_beyond_one_texture_renders_at_full_resolution(gl_context):
    """Where one texture would be downsampled (wider than the 3D texture size, or beyond the
    budget), Raycaster(bricked=True) renders it through bricks, level 0 where the view needs it."""
    limit = gl_context.info["GL_MAX_3D_TEXTURE_SIZE"]
    x = np.linspace(0.0, 1.0, limit + 40)
    wide = Volume(np.broadcast_to((127 + 120 * np.sin(40 * x)).astype(np.uint8), (4, 6, limit + 40)).copy(),
                  spacing=(1.0, 40.0, 40.0), name="wide")
    tf, _ = scene()
    camera = Camera.perspective((0.02, -0.2, 0.1), (0.2, 0.05, 0.06), (0, 0, 1), 30)
    caster = Raycaster(gl_context, bricked=True)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", VolRayWarning)  # no level-of-detail warning
            image = caster.render(wide, tf, camera, SIZE, SETTINGS)
        assert pyramid_of(wide) is not None and caster.stats["downsampled_uploads"] == 0
        assert 0 in caster.last_bricks.plan.levels() and image[..., 3].max() > 0.2
    finally:
        caster.release()
    volume = Volume(field(), name="blob")  # 960 KiB of voxels: beyond the budget as one texture
    tight = Raycaster(gl_context, gpu_memory_budget=900 * KIB, bricked=True, full_resolution=True)
    try:
        assert tight.volumes.choose_level(volume) > 0
        corner = Camera.perspective((0.15, -0.4, 0.12), (0.12, 0.1, 0.1), (0, 0, 1), 12)
        with warnings.catch_warnings():
            warnings.simplefilter("error", VolRayWarning)
            image = tight.render(volume, tf, corner, SIZE, SETTINGS)
        levels = tight.last_bricks.plan.levels()
        assert 0 < levels[0] < 18 and image[..., 3].max() > 0.2  # the bricks in view, at full resolution
    finally:
        tight.release()


def test_a_built_pyramid_keeps_the_ranges_skipping_reads(monkeypatch):
    """The slab by slab ranges equal core.occupancy.brick_ranges over the whole level: per brick
    of the pool for each level, per 8^3 for level 0 (the ray caster's empty-space skipping)."""
    import core.gpu.lod as lod
    from core.occupancy import BRICK, brick_ranges

    monkeypatch.setattr(lod, "_SLAB_BYTES", 50 * 40 * 2 * 8)  # slabs of a few bricks, to cross them
    data = np.random.default_rng(3).integers(0, 60000, (70, 40, 50)).astype(np.uint16)
    pyramid = build_pyramid(data, "noise")
    for got, want in zip(pyramid.fine_ranges, brick_ranges(data, BRICK), strict=True):
        np.testing.assert_array_equal(got, want)
    for level in (0, 1):
        for got, want in zip(pyramid.ranges[level], brick_ranges(np.asarray(pyramid.levels[level].data),
                                                                 BRICK_VOXELS), strict=True):
            np.testing.assert_array_equal(got, want)


class _OptionsRaycaster:
    """Stands in for core.gpu.Raycaster in the command line's test: keeps its options."""

    options: dict = {}
    last_frame_ms = 1.0
    renderer_name = "a stand-in"

    def __init__(self, **options) -> None:
        _OptionsRaycaster.options = options

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def render_request(self, request, size, depth=None):
        return np.zeros((size[1], size[0], 4), np.float32)


def test_the_brick_options_reach_the_ray_caster(monkeypatch, tmp_path):
    import core.bricks
    import core.gpu

    monkeypatch.setattr(core.gpu, "Raycaster", _OptionsRaycaster)
    monkeypatch.setattr(core.bricks, "_host_budget", None)
    out = str(tmp_path / "x.npy")
    base = ["render", "--volume", "builtin:sphere", "--dims", "8", "8", "8", "--size", "4", "4", "--out", out]
    assert main(base) == 0 and _OptionsRaycaster.options == {}
    assert main([*base, "--gpu-budget", "1.5G", "--full-resolution"]) == 0
    assert _OptionsRaycaster.options == {"gpu_memory_budget": 3 << 29, "full_resolution": True, "bricked": True}
    assert main([*base, "--host-budget", "512M"]) == 0
    assert _OptionsRaycaster.options == {"bricked": True} and core.bricks.host_budget() == 512 << 20


@pytest.mark.parametrize("compositing", ["mip", "iso", "btf"])
def test_every_compositing_reads_the_bricks(rc, compositing):
    volume = Volume(field(), name="blob")
    tf, camera = scene()
    settings = SETTINGS.replace(compositing=compositing)
    single = rc.render(volume, tf, camera, SIZE, settings)
    bricked = bricked_copy(volume)
    rc.full_resolution = True
    before = rc.stats["bricks_uploaded"]
    image = rc.render(bricked, tf, camera, SIZE, settings)
    assert rc.stats["bricks_uploaded"] - before == 23 and single[..., 3].max() > 0.5
    assert np.abs(image - single).max() < 1e-5


def test_a_time_slice_draws_what_is_resident_and_refines_to_the_full_plan(rc):
    """With progressive, a frame uploads the coarsest level and finer bricks for that long
    (one at least), the rest standing in coarser; frame by frame it reaches the whole plan,
    and then the image a frame without a slice renders."""
    volume = bricked_copy(Volume(field(), name="blob"))
    tf, camera = scene()
    rc.full_resolution = True
    rc.bricks.progressive = 0.0
    drawn = []
    for _ in range(40):
        image = rc.render(volume, tf, camera, SIZE, SETTINGS)
        drawn.append(rc.last_bricks.drawn)
        if rc.last_bricks.complete:
            break
    assert rc.last_bricks.complete and drawn == sorted(set(drawn)) and drawn[0] < drawn[-1]
    assert drawn[-1] == len(rc.last_bricks.plan.bricks) and image[..., 3].max() > 0.5
    rc.bricks.progressive = None
    np.testing.assert_array_equal(image, rc.render(volume, tf, camera, SIZE, SETTINGS))
