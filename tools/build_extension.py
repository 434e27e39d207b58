"""Build and validate the VolRay extension zip: ``python tools/build_extension.py``.

1. makes sure wheels/ holds the pinned moderngl and glcontext wheels for every platform and
   Python the manifest targets (pip download; the pip cache makes re-runs cheap),
2. writes that list into blender_manifest.toml (``--check`` fails instead when it differs),
3. runs ``blender_ext.py build`` and ``blender_ext.py validate`` (the tool bpy bundles, with
   Blender's own tag list) and prints the zip's path on the last line.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
WHEELS = ROOT / "wheels"
DIST = ROOT / "dist"

# One version for every platform: moderngl 5.13 has no macos-x64 wheels, 5.12 has them all.
PINS = {"moderngl": "5.12.0", "glcontext": "3.0.0"}
# Blender 4.2 - 4.5 run Python 3.11, Blender 5.x Python 3.13.
PYTHONS = ("3.11", "3.13")
# pip --platform tags per Blender platform, most specific first: pip does not widen them itself.
PLATFORM_TAGS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64",
                  "manylinux_2_5_x86_64", "manylinux1_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_11_0_arm64",),
    "macos-x64": ("macosx_10_13_x86_64", "macosx_10_9_x86_64"),
}
WHEEL_LIST = re.compile(r"^wheels = \[.*?^\]", re.MULTILINE | re.DOTALL)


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
    name, version, python_tag = wheel.stem.split("-")[:3]
    return (name == package and version == PINS[package] and python_tag == "cp" + python.replace(".", "")
            and platform in _blender_platforms(wheel))


def ensure_wheels() -> list[Path]:
    """The pinned wheels, one per (package, Python, platform), downloading what is missing."""
    WHEELS.mkdir(exist_ok=True)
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
    return sorted(set(chosen))


def manifest_with_wheels(text: str, wheels: list[Path]) -> str:
    if not WHEEL_LIST.search(text):
        raise SystemExit(f"{MANIFEST}: no 'wheels = [' ... ']' block to fill in")
    lines = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
    return WHEEL_LIST.sub(lambda _: "wheels = [\n" + lines + "]", text, count=1)


def run_blender_ext(*args: str) -> None:
    tags = blender_ext_path().parents[3] / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    cmd = [sys.executable, str(blender_ext_path()), *args, f"--valid-tags={tags}"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    if output:
        print(output)
    if result.returncode != 0:
        raise SystemExit(f"blender_ext.py {args[0]} failed (exit {result.returncode})")


def build(check: bool = False) -> Path:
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
    out = DIST / f"{manifest['id']}-{manifest['version']}.zip"
    run_blender_ext("build", "--source-dir", str(ROOT), "--output-filepath", str(out))
    run_blender_ext("validate", str(out))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="fail if the manifest's wheel list is stale instead of rewriting it")
    args = parser.parse_args(argv)
    print(build(check=args.check))
    return 0


if __name__ == "__main__":
    sys.exit(main())
