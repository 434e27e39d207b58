"""The bench's VTK sample count, the fixed per-frame cost and the headline: VTK's counting
shader counts the samples its rays take (against our own count of the same rays), the time at
VTK's quality is read off a curve as it says, and a smoke run of the three sections writes
their figures. The VTK parts skip where VTK (a benchmark extra) is not installed."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest

from core.bench.headline import time_at_error
from core.bench.results import HeadlinePoint

ROOT = Path(__file__).resolve().parents[1]
NO_VTK = "VTK is not installed (a benchmark extra: pip install -r requirements-bench.txt)"
needs_vtk = pytest.mark.skipif(find_spec("vtkmodules") is None, reason=NO_VTK)


def _point(rmse: float, ms: float, samples: int = 1) -> HeadlinePoint:
    return HeadlinePoint(renderer="preint", samples=samples, rmse=rmse, frame_ms=ms)


def test_time_at_error_interpolates_log_log_and_says_when_it_is_not_reached():
    curve = [_point(0.04, 10.0, 32), _point(0.01, 40.0, 128), _point(0.0025, 160.0, 512)]
    ms, at_first = time_at_error(curve, 0.02)  # half-way between the first two in log error
    assert ms == pytest.approx(20.0) and not at_first
    assert time_at_error(curve, 0.0025) == (pytest.approx(160.0), False)
    assert time_at_error(curve, 0.001) == (None, False)
    assert time_at_error(curve, 0.1) == (10.0, True)  # already there at its fewest samples: a bound


def _scene():
    from core.camera import Camera
    from core.transfer import ControlPoint, TransferFunction
    from core.volume import Volume

    z, y, x = np.mgrid[0:24, 0:24, 0:24]
    data = (255 * np.exp(-((x - 11.5) ** 2 + (y - 11.5) ** 2 + (z - 11.5) ** 2) / 60.0)).astype(np.uint8)
    volume = Volume(data=data)
    tf = TransferFunction([ControlPoint(0.0, (0.0, 0.0, 0.0), 0.0), ControlPoint(1.0, (1.0, 0.8, 0.6), 0.02)],
                          name="ramp")
    centre = np.asarray(volume.extent) / 2
    camera = Camera.perspective(centre + np.array([1.6, -2.2, 1.2]), centre)
    return volume, tf, camera




@needs_vtk
def test_vtk_counts_the_samples_its_rays_take():
    from core.bench.instrumentation import FETCHES, work_counts
    from core.bench.peer_vtk import VTKProcess, versus_settings
    from core.gpu.raycaster import Raycaster
    from core.request import make_request

    volume, tf, camera = _scene()
    size = (32, 32)
    step = versus_settings("post", False).step(volume.diagonal)
    with VTKProcess() as vtk:
        counts = vtk.counts(volume, tf, camera, size, step)
        halved = vtk.counts(volume, tf, camera, size, 2 * step)
    assert counts.shape == (32, 32) and counts.max() > 100
    assert counts.sum() / halved.sum() == pytest.approx(2.0, rel=0.05)
    with Raycaster() as rc:
        ours = work_counts(rc, make_request(volume, tf, camera, versus_settings("post", False)), size)[..., FETCHES]
    # the same rays through the same box at the same step: the same samples, but for the rays' ends
    assert counts.sum() / ours.sum() == pytest.approx(1.0, rel=0.05)


@pytest.fixture(scope="module")
def smoke_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    proc = subprocess.run([sys.executable, "-m", "core", "bench", "--smoke", "--no-progress", "--sections",
                           "versus,breakdown,headline", "--out-dir", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out


def test_smoke_run_writes_the_fixed_cost_and_the_headline(smoke_out):
    data = json.loads((smoke_out / "bench" / "results.json").read_text())
    fixed = data["breakdown"]["fixed"]
    assert 0 < fixed["gl_clear_ms"] and 0 < fixed["ours_frame_ms"] and fixed["samples"] == 2
    headline = data["headline"]
    assert headline["status"] == "ok" and headline["scenes"]
    renderers = {p["renderer"] for scene in headline["scenes"] for p in scene["points"]}
    assert {"post", "preint", "adaptive preint"} <= renderers
    page = (smoke_out / "BENCHMARKS.md").read_text()
    assert "## 17. The headline" in page and "is above the GL's empty frame" in page
    assert (smoke_out / "bench" / "headline.png").read_bytes()[:4] == b"\x89PNG"


@needs_vtk
def test_smoke_run_counts_vtk_samples_and_times_vtk_at_its_quality(smoke_out):
    data = json.loads((smoke_out / "bench" / "results.json").read_text())
    rows = [r for r in data["versus"]["rows"] if r.get("vtk_samples")]
    assert rows and all(r["samples"]["preint"] > 0 for r in rows)
    assert data["breakdown"]["fixed"]["vtk_ms"] > 0
    scenes = data["headline"]["scenes"]
    assert all(scene["vtk_quality"] > 0 and scene["vtk_quality_ms"] > 0 for scene in scenes)
    assert "per counted sample / VTK's" in (smoke_out / "BENCHMARKS.md").read_text()
