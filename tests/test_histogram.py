"""A first render that shows the data: core/histogram.py (window and starting TF) and
core/framing.py (a camera on the visible part)."""

from __future__ import annotations

import numpy as np
import pytest

from core.camera import default_camera
from core.framing import framing_camera, visible_bounds
from core.histogram import first_look, text_histogram
from core.io import open_volume
from core.reference import render_reference
from core.transfer import default_transfer_function
from core.volume import Volume

N = 48
CENTRE = np.array([14.0, 30.0, 20.0])  # voxels (x, y, z): off to one side
RADIUS = 6.0


def blob(background: float = 0.0, level: float = 160.0, spread: float = 8.0, dtype=np.uint8) -> Volume:
    """A noisy ball in an empty box with a thin noise floor, like a scan."""
    rng = np.random.default_rng(7)
    z, y, x = np.meshgrid(*(np.arange(N, dtype=np.float64),) * 3, indexing="ij")
    inside = (x - CENTRE[0]) ** 2 + (y - CENTRE[1]) ** 2 + (z - CENTRE[2]) ** 2 <= RADIUS ** 2
    data = np.where(inside, rng.normal(level, spread, inside.shape), background)
    noise = rng.random(inside.shape) < 0.3
    data = np.where(~inside & noise, background + np.sign(level - background) * rng.integers(1, 3, inside.shape),
                    data)
    return Volume(np.clip(data, 0, 255).astype(dtype), name="blob")


def test_the_heuristic_finds_the_object_and_its_values():
    volume = blob()
    look = first_look(volume)
    assert look.object_high and look.background is not None and look.background[1] <= 10
    lo, hi = look.window
    assert 125 <= lo <= 150 and 170 <= hi <= 195
    tf = look.transfer_function
    assert tf.rgba(np.array([0.0]))[0, 3] == 0.0 and tf.rgba(np.array([1.0]))[0, 3] > 0.05
    box_lo, box_hi = visible_bounds(volume, tf, look.window)
    np.testing.assert_allclose(box_lo * N, CENTRE - RADIUS, atol=2.0)
    np.testing.assert_allclose(box_hi * N, CENTRE + RADIUS + 1, atol=2.0)
    camera = framing_camera(volume, tf, look.window)
    np.testing.assert_allclose(camera.target * N, CENTRE + 0.5, atol=1.5)


def test_a_bright_background_puts_the_object_low():
    volume = blob(background=255.0, level=90.0)
    look = first_look(volume)
    assert not look.object_high and look.background[0] >= 245
    lo, hi = look.window
    assert 60 <= lo <= 80 and 100 <= hi <= 120
    alpha = look.transfer_function.rgba(np.array([0.0, 1.0]))[:, 3]
    assert alpha[0] > 0.05 and alpha[1] == 0.0


def test_first_look_renders_what_the_default_misses():
    volume = blob()
    look = first_look(volume)
    volume.window = look.window
    image = render_reference(volume, look.transfer_function, framing_camera(volume, look.transfer_function),
                             (16, 16), tolerance=1e-2, min_steps=128)
    assert image[..., 3].max() > 0.9 and (image[..., 3] > 0.1).mean() > 0.1


@pytest.mark.parametrize("data", [np.full((4, 5, 6), 7, np.uint8), np.full((4, 4, 4), 0.25, np.float32),
                                  np.array([np.nan, 1.0, 2.0, 3.0] * 16, np.float32).reshape(4, 4, 4),
                                  np.linspace(0, 1, 64, dtype=np.float32).reshape(4, 4, 4)])
def test_odd_volumes_give_a_valid_first_look(data):
    volume = Volume(data)
    look = first_look(volume)
    lo, hi = look.window
    assert np.isfinite([lo, hi]).all() and hi > lo
    assert np.isfinite(look.transfer_function.rgba(np.linspace(0, 1, 5))).all()
    box_lo, box_hi = visible_bounds(volume, look.transfer_function, look.window)
    assert np.all(box_hi > box_lo)
    assert len(text_histogram(volume).splitlines()) == 17


def test_binary_data_windows_from_the_background_edge():
    data = np.zeros((8, 8, 8), np.uint8)
    data[2:6, 2:6, 2:6] = 255
    look = first_look(Volume(data))
    assert look.window[0] <= 1.0 and look.window[1] == 255.0


def test_text_histogram_lines_and_shares():
    text = text_histogram(blob(), rows=8, width=20)
    lines = text.splitlines()
    assert len(lines) == 9 and "first-look window" in lines[-1]
    shares = [float(line.split()[-2 if line.endswith("<") else -1].rstrip("%")) for line in lines[:-1]]
    assert sum(shares) == pytest.approx(100.0, abs=0.1)
    assert shares[0] > 90  # the empty box dominates the first range


SHARED = [("hydrogenatom.raw", {"dims": (128, 128, 128), "dtype": "uint8"}), ("Daisy.pvm", {}),
          ("Bucky.pvm", {}), ("HeadMRVolume.mhd", {})]


@pytest.mark.parametrize("name, hints", SHARED, ids=[name for name, _ in SHARED])
def test_first_look_shows_the_shared_volumes(shared_volumes, name, hints):
    volume = open_volume(shared_volumes / name, **hints)
    look = first_look(volume)
    volume.window = look.window
    camera = framing_camera(volume, look.transfer_function)
    image = render_reference(volume, look.transfer_function, camera, (16, 16), tolerance=1e-2, min_steps=128)
    alpha = image[..., 3]
    assert alpha.max() > 0.9 and (alpha > 0.1).mean() > 0.15, (alpha.max(), (alpha > 0.1).mean())


def test_the_old_default_shows_nothing_of_the_hydrogen_atom(shared_volumes):
    """The issue's case, kept as the contrast to the test above."""
    volume = open_volume(shared_volumes / "hydrogenatom.raw", dims=(128, 128, 128), dtype="uint8")
    image = render_reference(volume, default_transfer_function(), default_camera(volume.extent), (16, 16),
                             tolerance=1e-2, min_steps=128)
    assert image[..., 3].max() < 0.05
