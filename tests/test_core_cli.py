"""`python -m core`: the commands users and scripts run."""

from __future__ import annotations

import dataclasses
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
    (["render", "--spacing", "1e308", "1e308", "1e308"], "spacing"),
    (["render", "--camera", "far.json"], "far.json: eye lies 1.73e+16"),
    (["render", "--camera", "farther.json"], "farther.json: eye lies inf"),
    (["render", "--dims", "1024", "1024", "1024", "--memory-budget", "4G"], "builtin:marschner-lobb"),
    (["render", "--out", "folder.npy"], "folder.npy: is a folder"),
    (["render", "--out", "missing/x.npy"], "missing/x.npy"),
    (["render", "--out", "/proc/volray.npy"], "/proc/volray.npy: cannot write"),
    (["render", "--tf", "deep.json"], "deep.json: not a readable JSON transfer function (nested too deeply)"),
    (["render", "--camera", "deep.json"], "deep.json: not a readable JSON camera (nested too deeply)"),
    (["render", "--tf", "tiny_unit.json"], "tiny_unit.json: unit"),
    (["render", "--tf", "bright.json", "--classification", "preint-approx"], "bright.json: point 0 (s=0.5): color"),
    (["render", "--termination", "nan"], "termination"),
    (["render", "--samples", "16385"], "samples"),
    (["render", "--table-size", "many"], "--table-size"),
    (["render", "--rays"], "--rays"),
    (["render", "--nonsense"], "--nonsense"),
    (["render", "--memory-budget", "lots"], "--memory-budget"),
    (["render", "--repeat", "-1"], "--repeat"),
    (["render", "--shading", "flat"], "--shading"),
    (["render", "--filter", "nearest"], "--filter"),
    (["render", "--iso", "1"], "iso"),
    (["render", "--gradient-opacity", "2"], "gradient_opacity"),
    (["render", "--light", "bad.json"], "bad.json: not a readable JSON lights"),
    (["render", "--light", "none.json"], "none.json: no such lights file"),
    (["render", "--light", "dark.json"], "dark.json: light 0: light strength"),
    (["render", "--light", "many.json"], "many.json: at most 4 lights"),
    (["render", "--light", "bare.json"], "bare.json: light 0: a directional light needs 'direction'"),
    (["frobnicate"], "frobnicate"),
    ([], "command"),
])
def test_bad_arguments_give_one_clear_error(tmp_path, args, message):
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "short.raw").write_bytes(b"\0" * 100)
    (tmp_path / "notes.txt").write_text("not a volume")
    (tmp_path / "far.json").write_text('{"eye": [1e16, 1e16, 1e16], "target": [0.5, 0.5, 0.5]}')
    (tmp_path / "farther.json").write_text('{"eye": [1e300, 0, 0], "target": [0.5, 0.5, 0.5]}')
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (tmp_path / "tiny_unit.json").write_text('{"points": [{"s": 0.5, "color": [1, 1, 1], "alpha": 0.5}], "unit": 1e-40}')
    (tmp_path / "bright.json").write_text('{"points": [{"s": 0.5, "color": [1e37, 1, 1], "alpha": 0.5}]}')
    (tmp_path / "folder.npy").mkdir()
    (tmp_path / "dark.json").write_text('{"lights": [{"type": "headlight", "strength": -1}]}')
    (tmp_path / "many.json").write_text('{"lights": [' + ", ".join(['{"type": "headlight"}'] * 5) + "]}")
    (tmp_path / "bare.json").write_text('{"lights": [{"type": "directional"}]}')
    small = args[:1] == ["render"] and "--size" not in args  # nothing slow before the error
    result = run_cli(*args, *(["--size", "8", "8"] if small else []), cwd=tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr  # one line, no usage block
    if "see python -m core" in result.stderr:  # argparse's errors point at --help
        assert result.stderr.startswith("error: ") and "--help" in result.stderr


def test_shading_light_and_filter_options_are_the_apis(tmp_path, gl):
    from core.camera import default_camera
    from core.lighting import Light, Shading

    volume = builtin_volume("marschner-lobb")
    tf, camera = default_transfer_function(), default_camera(volume.extent)
    light = {"type": "directional", "direction": [1, 0, 0], "color": [1, 0.5, 0.2], "strength": 2}
    (tmp_path / "light.json").write_text(json.dumps({"lights": [light]}))
    base = ["render", "--size", "24", "24", "--rays", "1", "--samples", "128", "--no-jitter"]
    renders = {"unlit": ["--shading", "none"], "headlight": [], "side": ["--light", "light.json"],
               "gooch-cubic": ["--shading", "gooch", "--filter", "cubic"], "mip": ["--compositing", "mip"]}
    for name, args in renders.items():
        result = run_cli(*base, *args, "--out", f"{name}.npy", cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    image = {name: np.load(tmp_path / f"{name}.npy") for name in renders}
    settings = RenderSettings(rays=1, samples=128, jitter=False)
    np.testing.assert_allclose(image["unlit"], gl.render(volume, tf, camera, (24, 24), settings.replace(
        shading="none")), atol=1e-5)
    np.testing.assert_allclose(image["headlight"], gl.render(volume, tf, camera, (24, 24), settings), atol=1e-5)
    side = Shading(model="phong", lights=(Light("directional", (1, 0, 0), (1, 0.5, 0.2), 2.0),))
    np.testing.assert_allclose(image["side"], gl.render(volume, tf, camera, (24, 24), settings, shading=side),
                               atol=1e-5)
    np.testing.assert_allclose(image["gooch-cubic"], gl.render(volume, tf, camera, (24, 24), settings.replace(
        shading="gooch", filter="cubic")), atol=1e-5)
    assert not np.allclose(image["unlit"], image["headlight"], atol=1e-3)  # the default is lit
    assert not np.allclose(image["headlight"], image["side"], atol=1e-3)
    np.testing.assert_allclose(image["mip"], gl.render(volume, tf, camera, (24, 24), settings.replace(
        compositing="mip", shading="none")), atol=1e-5)  # mip stays unlit under the default shading


HYDROGEN_HINTS = ["--dims", "128", "128", "128", "--dtype", "uint8"]


def test_a_volume_without_a_tf_gets_its_first_look_and_a_framing_camera(tmp_path, gl, shared_volumes):
    from core import open_volume
    from core.framing import framing_camera
    from core.histogram import first_look

    hydrogen = shared_volumes / "hydrogenatom.raw"
    base = ["render", "--volume", str(hydrogen), *HYDROGEN_HINTS, "--size", "32", "32", "--rays", "1",
            "--samples", "256", "--no-jitter"]
    result = run_cli(*base, "--out", "h.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    image = np.load(tmp_path / "h.npy")
    assert np.isfinite(image).all() and (image[..., 3] > 0.05).mean() > 0.1  # shows the atom
    volume = open_volume(hydrogen, dims=(128, 128, 128), dtype="uint8")
    look = first_look(volume)
    volume = dataclasses.replace(volume, window=look.window)
    camera = framing_camera(volume, look.transfer_function)
    np.testing.assert_allclose(image, gl.render(volume, look.transfer_function, camera, (32, 32), RenderSettings(
        rays=1, samples=256, jitter=False)), atol=1e-5)
    # the iso-surface at the middle of the first look's window: opaque where it is hit
    iso = run_cli(*base, "--compositing", "iso", "--iso", "0.5", "--out", "iso.npy", cwd=tmp_path)
    assert iso.returncode == 0, iso.stderr
    alpha = np.load(tmp_path / "iso.npy")[..., 3]
    assert (alpha == 1).mean() > 0.05 and set(np.unique(alpha)) <= {0.0, 1.0}
    # info: a histogram once it reads the voxels, the header alone otherwise
    info = run_cli("info", str(hydrogen), *HYDROGEN_HINTS, "--range", cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert "histogram" in info.stdout and "log scale" in info.stdout and "#" in info.stdout
    header = run_cli("info", str(hydrogen), *HYDROGEN_HINTS, cwd=tmp_path)
    assert header.returncode == 0 and "histogram" not in header.stdout


def test_a_png_name_that_is_not_utf8_is_refused_in_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run([sys.executable, "-m", "core", "render", "--size", "8", "8", "--out", b"\xff.png"],
                            cwd=tmp_path, env=env, capture_output=True, timeout=300)
    assert result.returncode == 2
    assert result.stderr.decode().startswith("error: b'\\xff.png': OpenImageIO takes UTF-8")
    assert len(result.stderr.splitlines()) == 1


def test_negative_numbers_in_e_notation_are_values(tmp_path):
    # argparse's own test for negative numbers does not know '-1e3'
    result = run_cli("render", "--window", "-1e3", "1e3", "--size", "8", "8", "--out", "w.npy", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    from core.cli import build_parser

    args = build_parser().parse_args(["render", "--window", "-1E-3", "-.5e1", "--termination", "1e-1"])
    assert args.window == [-0.001, -5.0] and args.termination == 0.1


class FakeRaycaster:
    """A ray caster that fails or warns as the GPU layer may; ``image`` is what it returns."""

    image = np.zeros((8, 8, 4), np.float32)
    error: Exception | None = None
    renderer_name, timing_method, last_frame_ms = "fake", "none", 0.0

    def __init__(self, **options) -> None:
        FakeRaycaster.options = options

    def __enter__(self):
        if self.error is not None:
            raise self.error
        return self

    def __exit__(self, *exc) -> None:
        pass

    def render_request(self, request, size, depth=None):
        import warnings

        FakeRaycaster.request = request

        from core.errors import VolRayWarning

        warnings.warn("the volume is drawn at level 1 of detail (half size):\nit does not fit", VolRayWarning,
                      stacklevel=2)
        return self.image


@pytest.fixture
def fake_gpu(monkeypatch):
    import core.gpu

    monkeypatch.setattr(core.gpu, "Raycaster", FakeRaycaster)
    monkeypatch.setattr(FakeRaycaster, "error", None)
    monkeypatch.setattr(FakeRaycaster, "image", np.zeros((8, 8, 4), np.float32))
    return FakeRaycaster


def test_every_volray_error_from_the_gpu_is_exit_2(fake_gpu, tmp_path, capsys):
    from core.cli import main
    from core.errors import GpuError

    fake_gpu.error = GpuError("a 16384x16384 RGBA32F framebuffer needs 4.00 GiB; the GPU allows 2.00 GiB")
    assert main(["render", "--size", "16384", "16384", "--out", str(tmp_path / "x.npy")]) == 2
    assert capsys.readouterr().err == "error: a 16384x16384 RGBA32F framebuffer needs 4.00 GiB; the GPU allows 2.00 GiB\n"


def test_warnings_are_one_line_and_the_image_is_written(fake_gpu, tmp_path, capsys):
    from core.cli import main

    assert main(["render", "--size", "8", "8", "--out", str(tmp_path / "x.npy")]) == 0
    err = capsys.readouterr().err
    assert err == "warning: the volume is drawn at level 1 of detail (half size): it does not fit\n"
    assert (tmp_path / "x.npy").is_file()
    assert fake_gpu.options == {}  # --no-downsample not given: the ray caster's own default


def test_gpu_and_memory_options_reach_the_core(fake_gpu, tmp_path):
    from core import limits
    from core.cli import main

    try:
        assert main(["render", "--no-downsample", "--memory-budget", "64M", "--size", "8", "8",
                     "--out", str(tmp_path / "x.npy")]) == 0
        assert fake_gpu.options == {"downsample": False} and limits.memory_budget() == 64 << 20
    finally:
        limits.set_memory_budget(None)


def test_non_finite_pixels_are_an_error_naming_the_settings(fake_gpu, tmp_path, capsys):
    from core.cli import main

    fake_gpu.image = np.full((8, 8, 4), np.nan, np.float32)
    assert main(["render", "--size", "8", "8", "--rays", "2", "--out", str(tmp_path / "x.npy")]) == 2
    err = capsys.readouterr().err.splitlines()[-1]  # after the fake's warning
    assert err.startswith("error: the renderer produced non-finite pixels") and err.endswith("(please report this)")
    for named in ("builtin:marschner-lobb", "default", "classification=preint", "rays=2", "table_size=256"):
        assert named in err
    assert not (tmp_path / "x.npy").exists()


def test_auto_samples_with_window_are_those_of_the_window_in_force(fake_gpu, tmp_path, capsys):
    import dataclasses

    from core.builtin import builtin_volume
    from core.cli import main
    from core.sampling import estimate_samples
    from core.transfer import default_transfer_function

    window = (0.3, 0.5)
    assert main(["render", "--samples", "auto", "--window", *map(str, window), "--size", "8", "8",
                 "--out", str(tmp_path / "x.npy")]) == 0
    volume = builtin_volume("marschner-lobb")
    expected = estimate_samples(dataclasses.replace(volume, window=window), default_transfer_function())
    assert expected != estimate_samples(volume, default_transfer_function())  # the window matters here
    assert fake_gpu.request.window == window and fake_gpu.request.settings.samples == expected
    assert f"--samples auto: {expected} samples per pixel" in capsys.readouterr().out


@pytest.mark.parametrize("compositing", ["ftb", "iso", "mip"])
def test_a_frame_resolves_its_settings_and_derives_its_shading_once(compositing, tmp_path, monkeypatch):
    from collections import Counter

    import core.sampling
    from core.cli import main
    from core.lighting import Shading

    calls: Counter = Counter()
    table_size_for, post_init = core.sampling.table_size_for, Shading.__post_init__
    monkeypatch.setattr(core.sampling, "table_size_for", lambda tf: calls.update(["resolve"]) or table_size_for(tf))
    monkeypatch.setattr(Shading, "__post_init__", lambda self: calls.update(["shading"]) or post_init(self))
    assert main(["render", "--samples", "auto", "--compositing", compositing, "--size", "8", "8",
                 "--out", str(tmp_path / "x.npy")]) == 0
    assert calls == {"resolve": 1, "shading": 1}
