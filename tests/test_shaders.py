"""The shader loader: #include pieces, #line directives that point back at the right file and
line, the ray limit as a define, no benchmark code in the production ray caster. String tests
need no GPU; one GL test checks that a real compiler's error comes back as file:line."""

from __future__ import annotations

import re

import pytest

from core import RenderSettings
from core.errors import VolRayError
from core.settings import MAX_RAYS
from core.shaders import LINE_BLOCK, SHADER_DIR, STAGES, compose, raycast_defines, translate_log

PROGRAMS = ("raycast", "preintegrate", "ceiling")
LINE = re.compile(r"^#line (\d+)(?: (\d+))?$")


def source_map(text: str, files: tuple[str, ...]) -> list[tuple[str, int, str]]:
    """(file, line, text) of every line after the first #line, by GLSL 330's rule (the line
    after '#line N S' is line N of source string S) and the loader's numbering (line n of file
    S is S * LINE_BLOCK + n)."""
    out, current = [], None
    for line in text.splitlines():
        match = LINE.match(line)
        if match:
            number = int(match.group(2) or 0)
            assert int(match.group(1)) // LINE_BLOCK == number
            current = [number, int(match.group(1)) % LINE_BLOCK]
            continue
        if current is not None:
            out.append((files[current[0]], current[1], line))
            current[1] += 1
    return out


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("name", PROGRAMS)
def test_every_composed_line_points_at_its_own_file_and_line(name, stage):
    composed = compose(name, stage, raycast_defines(RenderSettings()) if name == "raycast" else ())
    assert "#include" not in composed.text.replace("already included", "")
    mapped = source_map(composed.text, composed.files)
    assert mapped, "no #line directive"
    for file_name, line_number, text in mapped:
        if text.startswith("// ") and text.endswith("already included"):
            continue
        original = (SHADER_DIR / file_name).read_text().splitlines()
        assert original[line_number - 1] == text, (file_name, line_number)


def test_pieces_are_pasted_once_and_numbered_in_order():
    composed = compose("raycast", "fragment", raycast_defines(RenderSettings()))
    assert composed.files[0] == "raycast.glsl"
    assert {"ray.glsl", "slab.glsl", "boundary.glsl", "table_coord.glsl", "partial_step.glsl"} <= set(composed.files)
    assert composed.text.count("float table_coord(") == 1 and composed.text.count("void slab(") == 1
    # preintegrate.glsl reads its TF through the same table_coord
    assert "table_coord.glsl" in compose("preintegrate", "fragment").files


def test_the_ray_limit_is_the_settings_define_and_no_benchmark_code_is_in_the_ray_caster():
    for stage in STAGES:
        text = compose("raycast", stage, raycast_defines(RenderSettings())).text
        assert f"#define MAX_RAYS {MAX_RAYS}\n" in text
        assert "FETCH_ONLY" not in text
    fragment = compose("raycast", "fragment").text
    assert "u_subpixel[MAX_RAYS]" in fragment and "u_subpixel[16]" not in fragment
    assert "FETCH_ONLY" not in (SHADER_DIR / "raycast.glsl").read_text()
    # the ceiling fetches along the very same ray code
    assert "ray.glsl" in compose("ceiling", "fragment").files


def test_bare_constants_are_named():
    for path in SHADER_DIR.glob("*.glsl"):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if "const float" in line:
                continue
            for literal in ("1e30", "1e-20", "0.99999", "1e-7", "1e-6"):
                assert literal not in line, f"{path.name}:{number}: {literal}"


def test_count_work_code_sits_only_in_its_ifdef():
    depth = 0
    for line in (SHADER_DIR / "raycast.glsl").read_text().splitlines():
        stripped = line.strip()
        if stripped.startswith("#ifdef COUNT_WORK"):
            depth = 1
            continue
        if depth and stripped.startswith("#if"):
            depth += 1
        elif depth and stripped.startswith("#endif"):
            depth -= 1
        elif depth == 1 and stripped.startswith("#else"):
            depth = 0
        if not depth:
            assert not re.search(r"\bwork\b", stripped.split("//")[0]), line


def write(directory, files: dict[str, str]):
    for name, text in files.items():
        (directory / name).write_text(text)


def test_include_errors_name_the_file_and_line(tmp_path):
    write(tmp_path, {"a.glsl": "// a\n#include \"b.glsl\"\n", "b.glsl": "\n\n#include \"a.glsl\"\n",
                     "c.glsl": "#include \"missing.glsl\"\n"})
    with pytest.raises(VolRayError, match=r"b\.glsl:3: #include cycle a\.glsl -> b\.glsl -> a\.glsl"):
        compose("a", "fragment", directory=tmp_path)
    with pytest.raises(VolRayError, match=r"c\.glsl:1: .*missing\.glsl"):
        compose("c", "fragment", directory=tmp_path)
    chain = {f"d{i}.glsl": f'#include "d{i + 1}.glsl"\n' for i in range(12)} | {"d12.glsl": "\n"}
    write(tmp_path, chain)
    with pytest.raises(VolRayError, match="deeper than"):
        compose("d0", "fragment", directory=tmp_path)


def test_compiler_positions_are_translated_back_to_files():
    files = ("raycast.glsl", "ray.glsl")
    piece = LINE_BLOCK  # line 0 of file 1
    assert translate_log(f"0:12(3): error: x\n1:{piece + 4}(1): error: y", files) == \
        "raycast.glsl:12(3): error: x\nray.glsl:4(1): error: y"
    # Mesa names source 0 for some errors inside a piece: the line number still says which
    assert translate_log(f"0:{piece + 4}(1): error", files) == "ray.glsl:4(1): error"
    assert translate_log(f"1({piece + 7}) : error C0000: syntax", files) == "ray.glsl:7 : error C0000: syntax"
    assert translate_log(f"ERROR: 1:{piece + 9}: 'x' undeclared", files) == "ERROR: ray.glsl:9: 'x' undeclared"
    assert translate_log(f"5:{5 * piece + 9}(1): error", files) == f"5:{5 * piece + 9}(1): error"  # no such file


def test_a_real_compile_error_names_the_piece_and_its_line(gl_context, tmp_path):
    import moderngl

    write(tmp_path, {"prog.glsl": "#ifdef VERTEX_SHADER\nvoid main() { gl_Position = vec4(0.0); }\n#endif\n"
                                  "#ifdef FRAGMENT_SHADER\n#include \"piece.glsl\"\nout vec4 c;\n"
                                  "void main() { c = vec4(f()) + back_in_prog; }\n#endif\n",
                     "piece.glsl": "// a piece\n\nfloat f() { return undeclared_name; }\n"})
    vertex, fragment = (compose("prog", stage, directory=tmp_path) for stage in STAGES)
    with pytest.raises(moderngl.Error) as caught:
        gl_context.program(vertex_shader=vertex.text, fragment_shader=fragment.text)
    log = translate_log(str(caught.value), fragment.files)
    assert "piece.glsl:3(" in log and "prog.glsl:3(" not in log, log
    assert "prog.glsl:7(" in log and "back_in_prog" in log  # numbering resumes after the piece
    assert gl_context.error == "GL_NO_ERROR"


def test_the_light_limit_and_the_miss_distance_come_from_python_only():
    from core.lighting import MAX_LIGHTS
    from core.shaders import NO_HIT

    text = compose("raycast", "fragment", ("SHADING",)).text
    assert f"#define MAX_LIGHTS {MAX_LIGHTS}\n" in text and "light[MAX_LIGHTS]" in text
    assert float(text.split("#define NO_HIT ")[1].split()[0]) == NO_HIT
    for piece in SHADER_DIR.glob("*.glsl"):  # no second definition in any source
        source = piece.read_text()
        assert "#define MAX_LIGHTS" not in source and "NO_HIT =" not in source, piece.name
