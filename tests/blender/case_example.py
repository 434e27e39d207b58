"""The scripted render of docs/ADDON.md (docs/examples/render_volume.py) runs as documented."""

import runpy
import sys

from bpy_harness import ROOT, read_image

EXAMPLE = ROOT / "docs" / "examples" / "render_volume.py"


def test_the_documented_render_script(volray, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out.png"
    monkeypatch.setattr(sys, "argv", ["blender", "-b", "--python", str(EXAMPLE), "--", str(out)])
    runpy.run_path(str(EXAMPLE), run_name="__main__")
    assert f"wrote {out}" in capsys.readouterr().out
    image = read_image(out)
    assert image.shape == (480, 640, 4)
    assert image[..., 3].max() > 0.5 and image[0, 0, 3] == 0.0  # the volume, on transparent film


def test_the_docs_show_the_script_that_runs():
    docs = (ROOT / "docs" / "ADDON.md").read_text()
    block = docs.split("### Scripted render", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert block == EXAMPLE.read_text()
