"""The Blender add-on. The extension zips are built and validated here; the cases that need
Blender (tests/blender/case_*.py) run in one bpy process per file, because bpy may be imported
once per process and Blender's GL context must not meet this process's ``gl_context``, in the
bpy-only environment of each selected Blender line (tools/blender_env.py) against the zip for
its Python: the oldest and the newest line, or those VOLRAY_BLENDER_LINES names ("all", "4.2,5.0").
"""

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BLENDER_CASES = sorted((ROOT / "tests" / "blender").glob("case_*.py"))
PLATFORMS = {"linux-x64": "linux", "windows-x64": "win_amd64", "macos-arm64": "arm64", "macos-x64": "macosx_10"}


sys.path.insert(0, str(ROOT / "tools"))
import blender_env  # noqa: E402
import build_extension  # noqa: E402
from blender_lines import LINES, PYTHONS, blender_range, python_tag, selected  # noqa: E402

SELECTED_LINES = selected()

# renders and scratch files left in the root, in the extension's folders and in another one
STRAYS = (ROOT / "volray.png", ROOT / "core" / "volray.png", ROOT / "addon" / "notes.txt",
          ROOT / "docs" / "stray-render.png")


@pytest.fixture(scope="session")
def extension_zips() -> dict[str, Path]:
    """tools/build_extension.py --check: {python: zip}, built and validated by blender_ext.py,
    from a working tree that holds stray renders."""
    made = [p for p in STRAYS if not p.exists()]
    for path in made:
        path.write_bytes(b"\x89PNG\r\n\x1a\n not an extension file")
    try:
        result = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"), "--check"],
                                capture_output=True, text=True, cwd=ROOT)
    finally:
        for path in made:
            path.unlink()
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count("Success parsing TOML") == len(PYTHONS)  # blender_ext.py validate, each zip
    paths = [Path(line) for line in result.stdout.strip().splitlines()[-len(PYTHONS):]]
    assert paths[-1] == build_extension.zip_path(build_extension.this_python())  # this Python's zip last
    zips = {python: build_extension.zip_path(python) for python in PYTHONS}
    assert sorted(paths) == sorted(zips.values())
    assert all(path.is_file() for path in paths)
    return zips


@pytest.fixture(scope="session")
def extension_zip(extension_zips) -> Path:
    """The zip for the Python running the tests."""
    return extension_zips[build_extension.this_python()]


def _zip_manifest(path: Path) -> dict:
    return tomllib.loads(zipfile.ZipFile(path).read("blender_manifest.toml").decode())


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.split("."))


def test_manifest_names_wheels_for_every_platform_and_python():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert (manifest["schema_version"], manifest["id"], manifest["type"]) == ("1.0.0", "volray", "add-on")
    assert manifest["blender_version_min"] == "4.2.0"
    assert set(manifest["platforms"]) == set(PLATFORMS)
    wheels = [Path(w).name for w in manifest["wheels"]]
    assert {"moderngl", "glcontext", "numcodecs"} <= set(build_extension.PINS)
    for package in build_extension.PINS:
        assert len({w.split("-")[1] for w in wheels if w.startswith(package + "-")}) == 1  # one pinned version
        for python in ("cp311", "cp313"):
            for platform, tag in PLATFORMS.items():
                assert any(w.startswith(package + "-") and f"-{python}-" in w and tag in w for w in wheels), \
                    (package, python, platform)
    # the readers' pure dependencies: one py3-none-any (or py2.py3) wheel each, at the pinned version
    for package, version in build_extension.PURE_PINS.items():
        found = [w for w in wheels if w.lower().startswith(package.replace("-", "_") + "-")]
        assert len(found) == 1 and found[0].split("-")[1:] == [version, found[0].split("-")[2], "none", "any.whl"] \
            and "py3" in found[0].split("-")[2].split("."), (package, found)
    for package in ("pydicom", "tifffile", "nibabel", "packaging", "zarr"):
        assert package in build_extension.PURE_PINS
    for shipped in ("numpy", "openimageio", "openvdb", "requests"):  # Blender's own
        assert not any(w.lower().startswith(shipped) for w in wheels), shipped


def test_the_bundled_wheels_are_closed_under_their_requirements(monkeypatch):
    pinned = {Path(w).name for w in tomllib.loads((ROOT / "blender_manifest.toml").read_text())["wheels"]}
    wheels = build_extension.ensure_wheels()  # fetched here too: this may run before the build
    assert {w.name for w in wheels} == pinned
    assert build_extension.missing_requirements(wheels) == []
    # zarr asks numcodecs for its crc32c extra, which numcodecs itself does not need: unpinned, it is missing
    monkeypatch.delitem(build_extension.PINS, "crc32c")
    problems = build_extension.missing_requirements([w for w in wheels if not w.name.startswith("crc32c-")])
    assert problems and all(p.startswith("numcodecs-") and "crc32c>=2.7" in p for p in problems), problems


def _fake_wheel(folder: Path, name: str, *metadata: str) -> Path:
    path = folder / f"{name}-1.0-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(f"{name}-1.0.dist-info/METADATA", "\n".join(("Metadata-Version: 2.1", f"Name: {name}",
                                                                       "Version: 1.0", *metadata)) + "\n")
    return path


def test_a_missing_or_unfit_requirement_is_found(tmp_path):
    wheel = _fake_wheel(tmp_path, "reader", "Requires-Python: >=3.12", "Requires-Dist: numpy>=2.0",
                        "Requires-Dist: zipp; python_version < '3.12'", "Requires-Dist: lxml; extra == 'all'",
                        "Requires-Dist: packaging>=99")
    problems = build_extension.missing_requirements([wheel])
    assert any("needs Python >=3.12, Blender has 3.11" in p for p in problems)
    assert any("numpy>=2.0 on Python 3.11, Blender has 1.26.4" in p for p in problems)
    assert not any("numpy" in p and "3.13" in p for p in problems)
    assert any("zipp" in p and "3.11" in p and "PURE_PINS" in p for p in problems)
    assert not any("zipp" in p and "3.13" in p for p in problems)  # its marker is false there
    assert not any("lxml" in p for p in problems)  # an extra
    assert any("packaging>=99" in p and "the pin has" in p for p in problems)
    assert len(problems) == 5  # Python (3.11), numpy (3.11), zipp (3.11), packaging (3.11 and 3.13)


@pytest.mark.parametrize("python", PYTHONS)
def test_zip_holds_exactly_the_extension(extension_zips, python):
    names = {n for n in zipfile.ZipFile(extension_zips[python]).namelist() if not n.endswith("/")}
    manifest = _zip_manifest(extension_zips[python])
    wheels = {w.removeprefix("./") for w in manifest["wheels"]}
    assert names == {p.as_posix() for p in build_extension.extension_files()} | wheels
    for needed in ("blender_manifest.toml", "__init__.py", "addon/__init__.py", "addon/shaders/raycast.glsl",
                   "core/__init__.py", "core/gpu/raycaster.py", "core/io/nifti.py", "core/io/vtk.py"):
        assert needed in names
    # this Python's compiled wheels for each platform, no other Python's, every pure wheel
    compiled = {w for w in wheels if "-none-any" not in w}
    assert len(compiled) == len(build_extension.PINS) * len(PLATFORMS)
    assert all(f"-{python_tag(python)}-" in w for w in compiled), compiled
    assert len(wheels) == len(compiled) + len(build_extension.PURE_PINS)
    # the rest of the manifest is the repository's
    source = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    low, high = blender_range(python)
    assert {k: v for k, v in manifest.items() if k not in ("wheels", "blender_version_min", "blender_version_max")} \
        == {k: v for k, v in source.items() if k not in ("wheels", "blender_version_min")}
    assert (manifest["blender_version_min"], manifest.get("blender_version_max")) == (low, high)
    for stray in STRAYS:
        assert stray.relative_to(ROOT).as_posix() not in names
    for excluded in (".venv/", "tests/", "docs/", "tools/", ".git/", "dist/", "core/bench/", "pyproject.toml",
                     "README.md", "__pycache__/", ".pyc"):
        assert not any(n.startswith(excluded) or f"/{excluded}" in n or n.endswith(excluded) for n in names), excluded


def test_every_line_is_served_by_exactly_its_pythons_zip(extension_zips):
    """Each line's Blender lies in the version range of one zip, the one of the Python it runs
    (blender_version_max is exclusive in every line's installer)."""
    source = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert source["blender_version_min"] == blender_range(PYTHONS[0])[0]
    for known in LINES:
        serving = [python for python, path in extension_zips.items()
                   if _version(_zip_manifest(path)["blender_version_min"]) <= _version(known.bpy)
                   < _version(_zip_manifest(path).get("blender_version_max", "999.0.0"))]
        assert serving == [known.python], (known, serving)


def test_the_lines_a_run_selects(monkeypatch):
    monkeypatch.delenv("VOLRAY_BLENDER_LINES", raising=False)
    assert selected() == (LINES[0], LINES[-1]) and LINES[0].name == "4.2" and LINES[-1].name == "5.3"
    assert selected("all") == LINES
    assert [known.bpy for known in selected("4.5, 5.1")] == ["4.5.18", "5.1.2"]
    monkeypatch.setenv("VOLRAY_BLENDER_LINES", "5.0")
    assert [known.python for known in selected()] == ["3.11"]
    with pytest.raises(SystemExit, match="no Blender line '4.3'; known: 4.2, 4.5"):
        selected("4.3")


def test_the_interpreter_for_a_line_is_found(monkeypatch, tmp_path):
    """VOLRAY_PYTHON_X_Y wins when it runs that version; a wrong one is passed over."""
    this = build_extension.this_python()
    real = Path(getattr(sys, "_base_executable", sys.executable)).resolve()
    monkeypatch.setenv("VOLRAY_PYTHON_" + this.replace(".", "_"), str(tmp_path / "no-such-python"))
    assert blender_env.interpreter(this).resolve() == real
    other = next(python for python in PYTHONS if python != this)
    monkeypatch.setenv("VOLRAY_PYTHON_" + other.replace(".", "_"), sys.executable)  # the wrong version
    assert blender_env.interpreter(other).resolve() != real


@pytest.mark.parametrize("known", SELECTED_LINES, ids=[known.name for known in SELECTED_LINES])
def test_the_other_pythons_zip_is_refused(known, extension_zips, tmp_path):
    """The zip for another Python, installed in this line, is refused with Blender's own message
    naming the version range, and nothing of it is installed or enabled."""
    other = next(python for python in PYTHONS if python != known.python)
    low, high = blender_range(other)
    result = blender_env.run(known, ROOT / "tests" / "blender_env" / "install_zip.py", str(extension_zips[other]),
                             str(tmp_path / "report.json"))
    output = blender_env.without_noise(result.stdout + result.stderr)
    assert result.returncode == 0, output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report == {"installed": False, "enabled": False, "importable": False}, (report, output)
    if high is None:
        assert f"doesn't meet the minimum supported version ({low})" in output, output
    else:
        assert f"({high})" in output and "maximum" in output, output


@pytest.mark.parametrize("known", SELECTED_LINES, ids=[known.name for known in SELECTED_LINES])
def test_the_zips_core_runs_its_command_line(known, extension_zips, tmp_path):
    """``python -m core`` from the unpacked zip, in the line's Python with only what Blender
    ships (numpy, and OpenImageIO where that Blender bundles its module) and the zip's wheels
    installed beside it: the help lists no bench (the zip leaves it out), and the built-in
    volume renders."""
    unpacked, site = tmp_path / "volray", tmp_path / "site"
    zipfile.ZipFile(extension_zips[known.python]).extractall(unpacked)
    python = blender_env.ensure_env(known)
    distributions = sorted({w.name.split("-")[0] for w in (unpacked / "wheels").glob("*.whl")})
    subprocess.run([str(python), "-m", "pip", "--disable-pip-version-check", "install", "--quiet", "--no-deps",
                    "--no-index", "--find-links", str(unpacked / "wheels"), "--target", str(site), *distributions],
                   check=True, env=blender_env.clean_environment(), timeout=600)
    blender_site = sorted(python.parents[1].glob("lib/python*/site-packages/bpy/*/python/lib/python*/site-packages"))
    environment = dict(blender_env.clean_environment(), PYTHONPATH=os.pathsep.join(map(str, [site, *blender_site])))

    def core(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(python), "-m", "core", *args], cwd=unpacked, env=environment,
                              capture_output=True, text=True, timeout=600)

    help_text = core("--help")
    assert help_text.returncode == 0, help_text.stderr
    assert "{render,info}" in help_text.stdout, help_text.stdout
    assert core("render", "--help").returncode == 0
    rendered = core("render", "--size", "32", "32", "--out", str(tmp_path / "x.npy"))
    assert rendered.returncode == 0, rendered.stderr
    image = np.load(tmp_path / "x.npy")
    assert image.shape == (32, 32, 4) and np.isfinite(image).all() and image[..., 3].max() > 0.5
    if any((folder / "OpenImageIO").is_dir() for folder in blender_site):
        png = core("render", "--size", "32", "32", "--out", str(tmp_path / "x.png"))
        assert png.returncode == 0, png.stderr
        assert (tmp_path / "x.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("known,case", [(known, case) for known in SELECTED_LINES for case in BLENDER_CASES],
                         ids=[f"{known.name}-{case.stem}" for known in SELECTED_LINES for case in BLENDER_CASES])
def test_in_blender(known, case, extension_zips, tmp_path):
    result = blender_env.run_case(known, case, extension_zips[known.python], tmp_path / "bpy", timeout=1800)
    output = blender_env.without_noise(result.stdout + result.stderr)
    assert result.returncode == 0, f"exit status {result.returncode}\n{output}"
    print(output.strip().splitlines()[-1])
