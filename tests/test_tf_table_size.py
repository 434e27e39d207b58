"""The TF table is sized from the TF (RenderSettings.table_size None): a peak narrower than the
default table's spacing renders, where a 256-entry table loses it."""

from __future__ import annotations

import numpy as np
import pytest

from core import ControlPoint, RenderSettings, TransferFunction
from core.builtin import builtin_volume
from core.camera import default_camera
from core.sampling import resolve
from core.transfer import peak

SIZE = (32, 32)


@pytest.fixture(scope="module")
def scene():
    volume = builtin_volume("sphere", (48, 48, 48))
    # the peak lies between two nodes of a 256-entry table (127/255 and 128/255)
    tf = TransferFunction([ControlPoint(0.0, (1, 1, 1), 0.0), *peak(0.5003, 1e-3, (1.0, 0.8, 0.4), 0.9)],
                          unit=0.002, name="narrow peak")
    return volume, tf, default_camera(volume.extent)


@pytest.mark.parametrize("classification", ["post", "preint-approx"])
def test_a_narrow_peak_renders_with_the_tf_sized_table(gl, scene, classification):
    volume, tf, camera = scene
    settings = RenderSettings(shading="none", classification=classification, rays=1, samples=1024, jitter=False, coherence=False)
    auto = gl.render(volume, tf, camera, SIZE, settings)
    coarse = gl.render(volume, tf, camera, SIZE, settings.replace(table_size=256))
    assert coarse[..., 3].max() == 0.0  # the 256-entry table has no entry on the peak
    assert auto[..., 3].max() > 0.05
    assert resolve(settings, volume, tf).table_size > 4000
    assert np.isfinite(auto).all()
