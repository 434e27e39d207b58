"""Build and validate the VolRay extension zips: ``python tools/build_extension.py``.

1. makes sure wheels/ holds the pinned wheels: the compiled ones (moderngl, glcontext, zarr's
   numcodecs, pyyaml and crc32c, aiohttp and its own) for every platform and Python the
   manifest targets, and one pure (py3-none-any) wheel of each reader dependency and of their
   own dependencies, all checked to be closed under Requires-Dist (extras asked for included)
   for Blender's Pythons (pip download; the pip cache makes re-runs cheap),
2. writes that list into blender_manifest.toml (``--check`` fails instead when it differs),
3. for each of Blender's Pythons (tools/blender_lines.py), stages exactly what the extension
   is (INCLUDE, less EXCLUDE, the pure wheels and that Python's compiled ones) in dist/stage,
   so that nothing else in the working tree (a stray render, a scratch file) can be packed,
   with a manifest that lists those wheels and claims only the Blender lines running that
   Python, then runs ``blender_ext.py build`` on it and ``blender_ext.py validate`` (the tool
   bpy bundles, with Blender's own tag list): dist/volray-<version>-py311.zip, -py313.zip.

One zip per Python because Blender 4.2's installer may be handed only wheels its Python can
load: 4.2.0 filters wheels by platform alone, then keeps one per name and version, so a zip
holding the cp311 and cp313 moderngl installs whichever sorts last. The zips' paths are printed one a line, the one for
the Python running this script last.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from email.parser import Parser
from pathlib import Path

from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name

sys.path.insert(0, str(Path(__file__).resolve().parent))
from blender_lines import LINES, PYTHONS, blender_range, python_tag  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
WHEELS = ROOT / "wheels"
DIST = ROOT / "dist"

STAGE = DIST / "stage"
# What the extension is, as glob patterns relative to the repository root: the build packs
# nothing else (a render left in core/ is not a .py file).
INCLUDE = ("blender_manifest.toml", "__init__.py", "addon/**/*.py", "addon/shaders/*.glsl", "core/**/*.py")
EXCLUDE = ("core/bench",)  # benchmarks: a developer's tool, never run inside Blender

# Compiled wheels: one version for every platform and Python. moderngl 5.13 has no macos-x64
# wheels, 5.12 has them all. numcodecs, pyyaml (for donfig) and crc32c are zarr's: numcodecs
# 0.17 needs numpy 2, pyyaml 6.0.4+ has no macos-x64 wheels. aiohttp and the rest of that line
# are what fsspec reads OME-Zarr over HTTP(S) with.
PINS = {"moderngl": "5.12.0", "glcontext": "3.0.0", "numcodecs": "0.16.6", "pyyaml": "6.0.3", "crc32c": "2.9.post0",
        "aiohttp": "3.14.5", "frozenlist": "1.8.0", "multidict": "7.2.1", "propcache": "0.5.4", "yarl": "1.25.1"}
# What the readers import on use (core/io/_modules.py, core/io/zarr_store.py), and what those
# need in turn: pure wheels, one each. Each version is the newest that still installs on Python
# 3.11 with numpy 1.26 (Blender 4.2 - 5.0) and on every platform: tifffile 2026.4 needs Python
# 3.12, nibabel 5.4 numpy 2; zarr 3.1.4+ needs google-crc32c, which has no cp313 wheel for the
# macOS 11 that Blender supports (zarr 3.1.3 checksums with crc32c through numcodecs[crc32c]).
PURE_PINS = {"pydicom": "3.0.2", "tifffile": "2026.3.3", "nibabel": "5.3.2", "pynrrd": "1.1.3",
             "packaging": "26.4", "importlib-resources": "7.1.0", "typing-extensions": "4.16.0", "mrcfile": "1.5.4",
             "zarr": "3.1.3", "donfig": "0.8.1.post1", "fsspec": "2026.9.0", "aiohappyeyeballs": "2.7.1",
             "aiosignal": "1.4.0", "attrs": "26.1.0", "idna": "3.22"}
# What Blender's own Python holds that a bundled wheel may require (never bundled), the oldest
# version per Python: the numpy the lines on Python 3.11 bundle; bpy 5.1+ requires numpy >= 2.2.
BLENDER_SHIPS = {"numpy": {known.python: known.numpy or "2.2.0" for known in reversed(LINES)}}
# pip --platform tags per Blender platform, most specific first: pip does not widen them itself.
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64",
                  "manylinux_2_5_x86_64", "manylinux1_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_11_0_arm64",),
    "macos-x64": ("macosx_10_13_x86_64", "macosx_10_9_x86_64"),
}
WHEEL_LIST = re.compile(r"^wheels = \[.*?^\]", re.MULTILINE | re.DOTALL)
VERSION_MIN = re.compile(r'^blender_version_min = "[^"]*"$', re.MULTILINE)


def blender_ext_path() -> Path:
    """blender_ext.py as bundled with the bpy module of this Python."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("bpy is not installed in this Python: pip install bpy (see requirements-dev.txt)")
    found = sorted(Path(spec.submodule_search_locations[0]).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit("this bpy bundles no blender_ext.py")
    return found[-1]


def _blender_platforms(wheel: Path) -> set[str]:
    platform_tag = wheel.stem.split("-")[-1]
    return {p for p, tags in PLATFORM_TAGS.items() if any(t in platform_tag.split(".") for t in tags)}


def _matches(wheel: Path, package: str, python: str, platform: str) -> bool:
    name, version, tag = wheel.stem.split("-")[:3]
    return (canonicalize_name(name) == canonicalize_name(package) and version == PINS[package]
            and tag == python_tag(python)
            and platform in _blender_platforms(wheel))


def _pure_wheel(package: str) -> Path | None:
    # pure: py3-none-any, or py2.py3-none-any (mrcfile's)
    for wheel in sorted(WHEELS.glob("*-none-any.whl")):
        name, version, python = wheel.stem.split("-")[:3]
        if "py3" in python.split(".") and canonicalize_name(name) == canonicalize_name(package) and \
                version == PURE_PINS[package]:
            return wheel
    return None


def ensure_pure_wheels() -> list[Path]:
    """One py3-none-any wheel per PURE_PINS entry, downloading what is missing."""
    WHEELS.mkdir(exist_ok=True)
    chosen = []
    for package, version in PURE_PINS.items():
        if _pure_wheel(package) is None:
            print(f"downloading {package} {version}")
            subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
                            "--python-version", PYTHONS[0], "--dest", str(WHEELS), f"{package}=={version}"],
                           check=True)
        wheel = _pure_wheel(package)
        if wheel is None:
            raise SystemExit(f"pip found no pure (py3-none-any) wheel of {package} {version}")
        chosen.append(wheel)
    return chosen


def wheel_metadata(wheel: Path) -> tuple[str | None, list[str]]:
    """(Requires-Python, Requires-Dist lines) of a wheel, read from its METADATA."""
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        metadata = Parser().parsestr(archive.read(name).decode("utf-8"), headersonly=True)
    return metadata.get("Requires-Python"), metadata.get_all("Requires-Dist") or []


def _wheel_pythons(wheel: Path) -> tuple[str, ...]:
    """Blender's Pythons that load ``wheel``: all for a pure one, else the one its tag names."""
    tag = wheel.stem.split("-")[2]
    return PYTHONS if "py3" in tag.split(".") else tuple(p for p in PYTHONS if python_tag(p) == tag)


def missing_requirements(wheels: list[Path]) -> list[str]:
    """What the wheels require, on each of Blender's Pythons that loads them, that neither another
    pinned wheel nor Blender itself provides (at a version that satisfies it). A requirement with
    extras (zarr's numcodecs[crc32c]) holds the required wheel to what those extras add."""
    requirements_of = {wheel: wheel_metadata(wheel) for wheel in wheels}
    asked: dict[str, set[str]] = {}  # package -> the extras another wheel asks of it
    for _, lines in requirements_of.values():
        for line in lines:
            requirement = Requirement(line)
            if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
                asked.setdefault(canonicalize_name(requirement.name), set()).update(requirement.extras)
    pins = {canonicalize_name(k): v for k, v in (PINS | PURE_PINS).items()}
    problems = []
    for wheel, (requires_python, lines) in requirements_of.items():
        extras = {""} | asked.get(canonicalize_name(wheel.stem.split("-")[0]), set())
        for python in _wheel_pythons(wheel):
            if requires_python and python + ".0" not in SpecifierSet(requires_python):
                problems.append(f"{wheel.name} needs Python {requires_python}, Blender has {python}")
            for line in lines:
                requirement = Requirement(line)
                if requirement.marker is not None and not any(
                        requirement.marker.evaluate({"python_version": python, "python_full_version": python + ".0",
                                                     "extra": extra}) for extra in extras):
                    continue
                name = canonicalize_name(requirement.name)
                pinned = pins.get(name)
                shipped = BLENDER_SHIPS.get(name, {}).get(python)
                have = pinned or shipped
                if have is None:
                    problems.append(f"{wheel.name} requires {requirement} on Python {python}: "
                                    "add it to PURE_PINS (or PINS, compiled)")
                elif have not in requirement.specifier:
                    problems.append(f"{wheel.name} requires {requirement} on Python {python}, "
                                    f"{'the pin' if pinned else 'Blender'} has {have}")
    return problems


def ensure_wheels() -> list[Path]:
    """The pinned wheels: one per (package, Python, platform) for the compiled ones, one each
    for the pure ones, downloading what is missing; SystemExit where they are not closed under
    their requirements."""
    pure = ensure_pure_wheels()
    chosen = []
    for package in PINS:
        for python in PYTHONS:
            for platform, tags in PLATFORM_TAGS.items():
                have = [w for w in sorted(WHEELS.glob("*.whl")) if _matches(w, package, python, platform)]
                if not have:
                    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "--no-deps",
                           "--python-version", python, "--dest", str(WHEELS),
                           *(a for t in tags for a in ("--platform", t)), f"{package}=={PINS[package]}"]
                    print(f"downloading {package} {PINS[package]} for Python {python} on {platform}")
                    subprocess.run(cmd, check=True)
                    have = [w for w in sorted(WHEELS.glob("*.whl")) if _matches(w, package, python, platform)]
                if not have:
                    raise SystemExit(f"pip found no {package} {PINS[package]} wheel for Python {python} on {platform}")
                chosen.append(have[0])
    wheels = sorted(set(chosen) | set(pure))
    if problems := missing_requirements(wheels):
        raise SystemExit("the bundled wheels are not self-contained:\n  " + "\n  ".join(problems))
    return wheels


def _excluded(relative: Path) -> bool:
    return (any(Path(e) in relative.parents for e in EXCLUDE)
            or any(part == "__pycache__" or part.startswith(".") for part in relative.parts))


def extension_files() -> list[Path]:
    """The repository's files that make the extension (INCLUDE less EXCLUDE), relative to ROOT."""
    found: set[Path] = set()
    for pattern in INCLUDE:
        matches = [p.relative_to(ROOT) for p in ROOT.glob(pattern) if p.is_file()]
        if not matches:
            raise SystemExit(f"{pattern}: listed in INCLUDE but matches no file")
        found.update(p for p in matches if not _excluded(p))
    return sorted(found)


def wheels_for(python: str, wheels: list[Path]) -> list[Path]:
    """The pure wheels and the compiled ones built for ``python``."""
    return [w for w in wheels if "py3" in w.stem.split("-")[2].split(".") or w.stem.split("-")[2] == python_tag(python)]


def stage(wheels: list[Path], manifest_text: str) -> Path:
    """dist/stage holding exactly the extension's files, ``wheels`` and the manifest
    ``manifest_text``, afresh."""
    shutil.rmtree(STAGE, ignore_errors=True)
    for relative in extension_files():
        target = STAGE / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / relative, target)
    (STAGE / MANIFEST.name).write_text(manifest_text)
    (STAGE / "wheels").mkdir()
    for wheel in wheels:
        shutil.copy2(wheel, STAGE / "wheels" / wheel.name)
    return STAGE


def manifest_with_wheels(text: str, wheels: list[Path]) -> str:
    if not WHEEL_LIST.search(text):
        raise SystemExit(f"{MANIFEST}: no 'wheels = [' ... ']' block to fill in")
    lines = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
    return WHEEL_LIST.sub(lambda _: "wheels = [\n" + lines + "]", text, count=1)


def manifest_for(python: str, text: str, wheels: list[Path]) -> str:
    """The manifest of the zip for ``python``: ``wheels`` (those for that Python), and the
    Blender range of the lines that run it (blender_version_min/max; the maximum is exclusive)."""
    low, high = blender_range(python)
    text, found = VERSION_MIN.subn(f'blender_version_min = "{low}"' + (f'\nblender_version_max = "{high}"'
                                                                        if high else ""), text, count=1)
    if not found:
        raise SystemExit(f"{MANIFEST}: no blender_version_min line to set")
    return manifest_with_wheels(text, wheels)


def zip_path(python: str, manifest: dict | None = None) -> Path:
    """dist/<id>-<version>-py311.zip: where the zip for ``python`` is built."""
    manifest = manifest or tomllib.loads(MANIFEST.read_text())
    return DIST / f"{manifest['id']}-{manifest['version']}-py{python.replace('.', '')}.zip"


def run_blender_ext(*args: str) -> None:
    tags = blender_ext_path().parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    cmd = [sys.executable, str(blender_ext_path()), *args, f"--valid-tags={tags}"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    if output:
        print(output)
    if result.returncode != 0:
        raise SystemExit(f"blender_ext.py {args[0]} failed (exit {result.returncode})")


def build(check: bool = False) -> dict[str, Path]:
    """Builds and validates the zip of every Python: {python: zip}."""
    wheels = ensure_wheels()
    text = MANIFEST.read_text()
    wanted = manifest_with_wheels(text, wheels)
    if wanted != text:
        if check:
            raise SystemExit(f"{MANIFEST}: the wheel list is out of date; run {Path(__file__).name} without --check")
        MANIFEST.write_text(wanted)
        print(f"updated the wheel list in {MANIFEST.name} ({len(wheels)} wheels)")
    manifest = tomllib.loads(wanted)
    DIST.mkdir(exist_ok=True)
    zips = {}
    for python in PYTHONS:
        out = zip_path(python, manifest)
        chosen = wheels_for(python, wheels)
        run_blender_ext("build", "--source-dir", str(stage(chosen, manifest_for(python, wanted, chosen))),
                        "--output-filepath", str(out))
        run_blender_ext("validate", str(out))
        zips[python] = out
    return zips


def this_python() -> str:
    return f"{sys.version_info[0]}.{sys.version_info[1]}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="fail if the manifest's wheel list is stale instead of rewriting it")
    args = parser.parse_args(argv)
    zips = build(check=args.check)
    for python in sorted(zips, key=lambda p: p == this_python()):  # this Python's zip last
        print(zips[python])
    return 0


if __name__ == "__main__":
    sys.exit(main())
