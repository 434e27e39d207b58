"""`python -m core`: the commands users and scripts run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import Camera, RenderSettings, TransferFunction
from core.builtin import builtin_volume
from core.transfer import default_transfer_function

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "core", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def read_png(path: Path) -> np.ndarray:
    import OpenImageIO as oiio  # noqa: N813

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # read PNG's straight alpha as stored
    inp = oiio.ImageInput.open(str(path), config)
    pixels = inp.read_image("uint8")
    inp.close()
    return pixels


def test_render_with_no_arguments_writes_the_default_png(tmp_path):
    result = run_cli("render", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    png = read_png(tmp_path / "volray.png")
    assert png.shape == (512, 512, 4)
    alpha = png[..., 3]
    assert alpha[0, 0] == 0 and alpha.max() > 200  # transparent background, an opaque shell
    assert (alpha > 0).mean() > 0.1


def test_npy_and_exr_hold_premultiplied_float_rgba(tmp_path, gl):
    import OpenImageIO as oiio  # noqa: N813

    args = ["render", "--size", "48", "32", "--rays", "2", "--samples", "128", "--no-jitter"]
    assert run_cli(*args, "--out", "a.npy", cwd=tmp_path).returncode == 0
    assert run_cli(*args, "--out", "a.exr", cwd=tmp_path).returncode == 0
    assert run_cli(*args, "--out", "a.png", cwd=tmp_path).returncode == 0
    npy = np.load(tmp_path / "a.npy")
    assert npy.shape == (32, 48, 4) and npy.dtype == np.float32
    exr = oiio.ImageInput.open(str(tmp_path / "a.exr"))
    np.testing.assert_allclose(exr.read_image("float"), npy, atol=1e-6)
    exr.close()
    # the CLI's image is the API's image
    volume = builtin_volume("marschner-lobb")
    from core.camera import default_camera

    api = gl.render(volume, default_transfer_function(), default_camera(volume.extent), (48, 32),
                    RenderSettings(rays=2, samples=128, jitter=False))
    np.testing.assert_allclose(npy, api, atol=1e-5)
    # PNG: straight alpha, 8 bits
    png = read_png(tmp_path / "a.png").astype(np.float64) / 255
    covered = npy[..., 3] > 0.2
    straight = npy[..., :3] / np.maximum(npy[..., 3:], 1e-6)
    assert np.abs(png[..., :3][covered] - np.clip(straight[covered], 0, 1)).max() <= 1 / 255 + 1e-6
    assert np.abs(png[..., 3] - npy[..., 3]).max() <= 0.5 / 255 + 1e-6


def test_repeat_prints_the_median_frame_time_last(tmp_path):
    result = run_cli("render", "--size", "32", "32", "--repeat", "3", "--out", "x.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    last = result.stdout.strip().splitlines()[-1]
    assert last.startswith("frame_ms=") and float(last.split("=")[1]) > 0


def test_tf_and_camera_files_drive_the_render(tmp_path, gl):
    tf = TransferFunction.from_dict({"points": [{"s": 0.3, "color": [0, 1, 0], "alpha": 0.0},
                                                {"s": 0.6, "color": [1, 0, 1], "alpha": 0.7}], "unit": 0.02})
    camera = Camera.orthographic((0.5, 0.5, 3), (0.5, 0.5, 0.5), (0, 1, 0), 1.1)
    (tmp_path / "tf.json").write_text(json.dumps(tf.to_dict()))
    (tmp_path / "cam.json").write_text(json.dumps(camera.to_dict()))
    result = run_cli("render", "--volume", "builtin:tori", "--tf", "tf.json", "--camera", "cam.json",
                     "--size", "24", "24", "--classification", "post", "--compositing", "btf",
                     "--rays", "1", "--samples", "200", "--no-coherence", "--out", "t.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    api = gl.render(builtin_volume("tori"), tf, camera, (24, 24), RenderSettings(
        classification="post", compositing="btf", rays=1, samples=200, coherence=False))
    np.testing.assert_allclose(np.load(tmp_path / "t.npy"), api, atol=1e-5)


def test_raw_volume_and_info(tmp_path):
    data = (np.arange(20 * 10 * 6) % 251).astype(">u2").reshape(6, 10, 20)
    data.tofile(tmp_path / "v.raw")
    hints = ["--dims", "20", "10", "6", "--dtype", "uint16", "--byte-order", "big", "--spacing", "1", "1", "2"]
    info = run_cli("info", "v.raw", *hints, "--json", "--range", cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    d = json.loads(info.stdout)
    assert d["dims"] == [20, 10, 6] and d["dtype"] == "uint16" and d["spacing"] == [1.0, 1.0, 2.0]
    assert d["range"] == [0.0, 250.0]
    result = run_cli("render", "--volume", "v.raw", *hints, "--window", "0", "300", "--size", "16", "16",
                     "--out", "v.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert np.isfinite(np.load(tmp_path / "v.npy")).all()


@pytest.mark.parametrize("args, message", [
    (["render", "--samples", "0"], "samples"),
    (["render", "--rays", "99"], "rays"),
    (["render", "--size", "0", "10"], "image size"),
    (["render", "--volume", "missing.raw", "--dims", "2", "2", "2"], "missing.raw"),
    (["render", "--volume", "builtin:teapot"], "teapot"),
    (["render", "--tf", "bad.json"], "bad.json"),
    (["render", "--camera", "nope.json"], "nope.json"),
    (["render", "--out", "x.jpg"], "x.jpg"),
    (["render", "--termination", "2"], "termination"),
    (["render", "--volume", "short.raw", "--dims", "8", "8", "8"], "truncated"),
    (["info", "short.raw"], "give dims"),
    (["info", "notes.txt"], "notes.txt"),
])
def test_bad_arguments_give_one_clear_error(tmp_path, args, message):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "short.raw").write_bytes(b"\0" * 100)
    (tmp_path / "notes.txt").write_text("not a volume")
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
