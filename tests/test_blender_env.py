"""Every format inside a Blender that holds only what Blender ships (issue 11): the extension
zip installed into the bpy-only environment of tools/blender_env.py, one file or folder of each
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
from make_files import write_every_format  # noqa: E402

from core.io import open_volume  # noqa: E402

pytest.importorskip("nibabel", reason="nibabel is in requirements.txt")


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory):
    """(cases, report) of one bpy-only run over every format."""
    root = tmp_path_factory.mktemp("every-format")
    cases = write_every_format(root / "files")
    (root / "cases.json").write_text(json.dumps(cases))
    zip_path = build_extension.build(check=True)[build_extension.this_python()]
    result = blender_env.run(ROOT / "tests" / "blender_env" / "import_every_format.py", str(zip_path),
                             str(root / "cases.json"), str(root / "report.json"))
    output = "\n".join(line for line in (result.stdout + result.stderr).splitlines() if "EGL_BAD_MATCH" not in line)
    assert result.returncode == 0, output
    return cases, json.loads((root / "report.json").read_text())


def test_the_environment_holds_only_what_blender_ships(blender_run):
    _, report = blender_run
    assert report["before"] == {m: False for m in blender_env.NOT_IN_BLENDER}, report["before"]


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
        assert "error" not in seen, (case["name"], seen["error"])
        assert seen["result"] == ["FINISHED"] and seen["volumes"] == 1, (case["name"], seen)
        expected = open_volume(case["path"], **case["options"])  # the development environment's core
        assert seen["dims"] == list(expected.dims), case["name"]
        assert seen["dtype"] == str(expected.data.dtype), case["name"]
        assert seen["spacing"] == pytest.approx(expected.spacing), case["name"]
        assert seen["total"] == pytest.approx(float(np.asarray(expected.data, np.float64).sum())), case["name"]
        assert seen["object"] == Path(case["path"]).name.split(".")[0], case["name"]  # blob.nii.gz: blob
        assert seen["finite"] and seen["alpha_max"] > 0.05 and seen["lit_pixels"] > 20, (case["name"], seen)
