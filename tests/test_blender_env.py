"""Every format inside a Blender that holds only what Blender ships: the extension zip for the
line's Python installed into the line's bpy-only environment (tools/blender_env.py; the
oldest and the newest line, or those VOLRAY_BLENDER_LINES names), one file or folder of each
format imported through the add-on's operator and rendered there, checked here against what
the development environment's core reads from the same files."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "tests" / "blender_env"))
import blender_env  # noqa: E402
import build_extension  # noqa: E402
from blender_lines import selected  # noqa: E402
from make_files import write_every_format  # noqa: E402

from core.io import open_volume  # noqa: E402

pytest.importorskip("nibabel", reason="nibabel is in requirements.txt")

# cases read by a module Blender ships (not the extension), which the bpy wheel of some lines lacks
NEEDS_BLENDERS = {"png-folder": "OpenImageIO", "vdb": "openvdb"}


@pytest.fixture(scope="session")
def extension_zips() -> dict:
    return build_extension.build(check=True)


@pytest.fixture(scope="module", params=selected(), ids=lambda known: known.name)
def blender_run(request, tmp_path_factory, extension_zips):
    """(cases, report) of one bpy-only run over every format in one line."""
    known = request.param
    root = tmp_path_factory.mktemp(f"every-format-{known.name}")
    cases = write_every_format(root / "files")
    (root / "cases.json").write_text(json.dumps(cases))
    result = blender_env.run(known, ROOT / "tests" / "blender_env" / "import_every_format.py",
                             str(extension_zips[known.python]), str(root / "cases.json"), str(root / "report.json"))
    output = blender_env.without_noise(result.stdout + result.stderr)
    assert result.returncode == 0, f"exit status {result.returncode}\n{output}"
    return cases, json.loads((root / "report.json").read_text())


def test_the_environment_holds_only_what_blender_ships(blender_run):
    _, report = blender_run
    assert report["before"] == {m: False for m in blender_env.NOT_IN_BLENDER}, report["before"]
    assert set(report["blender_has"]) == set(NEEDS_BLENDERS.values())


def test_the_readers_modules_come_from_the_extensions_wheels(blender_run):
    _, report = blender_run
    for name, path in report["modules"].items():
        assert path is not None and path.startswith(report["extension_site"]), (name, path)


def test_every_format_imports_and_renders(blender_run):
    cases, report = blender_run
    formats = {case["name"] for case in cases}
    assert formats >= {"raw", "pvm", "nrrd", "nrrd-multi-file", "metaimage", "tiff", "tiff-folder", "png-folder", "dicom-folder",
                       "nifti", "vtk", "vti", "vdb"}
    for case in cases:
        seen = report["cases"][case["name"]]
        module = NEEDS_BLENDERS.get(case["name"])
        if module is not None and not report["blender_has"][module]:  # a clear refusal naming it, no crash
            assert module in seen.get("error", ""), (case["name"], seen)
            continue
        assert "error" not in seen, (case["name"], seen["error"])
        assert seen["result"] == ["FINISHED"] and seen["volumes"] == 1, (case["name"], seen)
        expected = open_volume(case["path"], **case["options"])  # the development environment's core
        assert seen["dims"] == list(expected.dims), case["name"]
        assert seen["dtype"] == str(expected.data.dtype), case["name"]
        assert seen["spacing"] == pytest.approx(expected.spacing), case["name"]
        assert seen["total"] == pytest.approx(float(np.asarray(expected.data, np.float64).sum())), case["name"]
        assert seen["object"] == Path(case["path"]).name.split(".")[0], case["name"]  # blob.nii.gz: blob
        assert seen["finite"] and seen["alpha_max"] > 0.05 and seen["lit_pixels"] > 20, (case["name"], seen)
