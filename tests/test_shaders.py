"""The shader loader: where the GLSL folders are (checkout and extension zip), #include pieces
found through an ordered list of folders, #line directives that point back at the right file
and line, the ray limit as a define, no benchmark code in the shipped shaders; uniforms and
texture units. String tests need no GPU; GL tests check that a real compiler's error comes back
as file:line and how uniforms are set."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from core import RenderSettings
from core.bench.instrumentation import BENCH_SHADERS, COUNT_WORK, PROGRAMS
from core.errors import SettingsError, VolRayError
from core.gpu.gl import TEXTURE_UNITS, set_uniforms, write_uniform
from core.gpu.programs import declared_uniforms
from core.gpu.variants import variant_defines
from core.lighting import Shading
from core.settings import MAX_RAYS
from core.shaders import (
    LINE_BLOCK,
    SHADER_DIR,
    SHIPPED,
    STAGES,
    compose,
    find_shader,
    raycast_defines,
    shader_folder,
    translate_log,
)

ROOT = Path(__file__).resolve().parents[1]
# each program and the folders it is composed from
FOLDERS = {"raycast": SHIPPED, "preintegrate": SHIPPED, "ceiling": PROGRAMS.folders}
LINE = re.compile(r"^#line (\d+)(?: (\d+))?$")
HOOK = re.compile(r"^#define (ON_\w+)\(([^)]*)\)(.*)$")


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
@pytest.mark.parametrize("name", FOLDERS)
def test_every_composed_line_points_at_its_own_file_and_line(name, stage):
    folders = FOLDERS[name]
    composed = compose(name, stage, raycast_defines(RenderSettings()) if name == "raycast" else (), folders)
    assert "#include" not in composed.text.replace("already included", "")
    mapped = source_map(composed.text, composed.files)
    assert mapped, "no #line directive"
    for file_name, line_number, text in mapped:
        if text.startswith("// ") and text.endswith("already included"):
            continue
        original = find_shader(file_name, folders).read_text().splitlines()
        assert original[line_number - 1] == text, (file_name, line_number)


def test_pieces_are_pasted_once_and_numbered_in_order():
    composed = compose("raycast", "fragment", raycast_defines(RenderSettings()))
    assert composed.files[0] == "raycast.glsl"
    assert {"ray.glsl", "slab.glsl", "boundary.glsl", "table_coord.glsl", "partial_step.glsl"} <= set(composed.files)
    assert composed.text.count("vec2 table_axis(") == 1 and composed.text.count("void slab(") == 1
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
    # the ceiling fetches along the very same ray code, from the shipped folder
    composed = compose("ceiling", "fragment", (), PROGRAMS.folders)
    assert "ray.glsl" in composed.files and find_shader("ray.glsl", PROGRAMS.folders) == SHADER_DIR / "ray.glsl"


def test_bare_constants_are_named():
    for path in [*SHADER_DIR.glob("*.glsl"), *BENCH_SHADERS.glob("*.glsl")]:
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if "const float" in line:
                continue
            for literal in ("1e30", "1e-20", "0.99999", "1e-7", "1e-6"):
                assert literal not in line, f"{path.name}:{number}: {literal}"


def hooks(path: Path) -> dict[str, list[tuple[str, str]]]:
    """Each ON_* hook a march_hooks.glsl defines: [(parameters, body)], one per #define."""
    out: dict[str, list[tuple[str, str]]] = {}
    for line in path.read_text().splitlines():
        match = HOOK.match(line)
        if match:
            out.setdefault(match.group(1), []).append((match.group(2), match.group(3).split("//")[0].strip()))
    return out


def test_the_shipped_shaders_hold_no_instrumentation():
    for path in SHADER_DIR.glob("*.glsl"):
        code = "\n".join(line.split("//")[0] for line in path.read_text().splitlines())
        assert not re.search(r"COUNT_WORK|ABLATE|\bwork\b", code), path.name
    shipped = hooks(SHADER_DIR / "march_hooks.glsl")
    assert shipped and all(body == "" for ((_, body),) in shipped.values())  # each once, empty
    # every hook is called where the march does the thing it names
    march = "".join((SHADER_DIR / name).read_text() for name in ("raycast.glsl", "walk.glsl"))
    assert all(f"{name}(" in march.replace(f"#define {name}(", "") for name in shipped)
    text = compose("raycast", "fragment", raycast_defines(RenderSettings())).text
    assert "work" not in re.findall(r"\w+", text)


def test_the_bench_hooks_define_each_shipped_hook_in_every_build():
    shipped, bench = hooks(SHADER_DIR / "march_hooks.glsl"), hooks(BENCH_SHADERS / "march_hooks.glsl")
    assert set(bench) == set(shipped)
    for name, definitions in bench.items():
        assert {parameters for parameters, _ in definitions} == {shipped[name][0][0]}, name
        assert any(body for _, body in definitions), f"{name}: the bench never uses it"
    # the counting build replaces the shipped hooks with its own, found first
    composed = compose("raycast", "fragment", (*raycast_defines(RenderSettings()), *COUNT_WORK.defines),
                       COUNT_WORK.folders)
    assert "vec4 work = vec4(0.0);" in composed.text and "march_hooks.glsl" in composed.files


def test_a_folder_first_in_line_replaces_the_pieces_it_holds(tmp_path):
    write(tmp_path, {"slab.glsl": "// replaced\nvoid slab(vec3 o, vec3 d, vec3 lo, vec3 hi, out float a, out float b) "
                                  "{ a = 0.0; b = 1.0; }\n"})
    replaced = compose("ceiling", "fragment", (), (tmp_path, *PROGRAMS.folders)).text
    assert "// replaced" in replaced and "// replaced" not in compose("ceiling", "fragment", (), PROGRAMS.folders).text
    with pytest.raises(SettingsError, match="no shader program 'ceiling'"):
        compose("ceiling", "fragment")  # a bench program is not in the shipped folder


def test_the_shader_folders_of_a_checkout():
    assert shader_folder() == SHADER_DIR == ROOT / "addon" / "shaders"
    assert shader_folder("bench") == BENCH_SHADERS == ROOT / "core" / "bench" / "shaders"
    with pytest.raises(SettingsError, match="shader folder must be one of"):
        shader_folder("addon")


def test_the_extension_finds_its_shaders_and_has_no_bench_folder(tmp_path):
    """The extension's files (tools/build_extension.py's list), staged as its zip holds them:
    the loader finds addon/shaders there, and says the bench's folder is missing."""
    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "tools" / "build_extension.py")
    build_extension = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_extension)
    for relative in build_extension.extension_files():
        (tmp_path / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / relative, tmp_path / relative)
    script = ("import sys; from core.shaders import compose, shader_folder; from core.errors import VolRayError\n"
              "print(shader_folder()); compose('raycast', 'fragment')\n"
              "try: shader_folder('bench')\nexcept VolRayError as e: print(e)\n")
    result = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
                            timeout=120, env={"PYTHONPATH": str(tmp_path), "PYTHONNOUSERSITE": "1"})
    assert result.returncode == 0, result.stderr
    folder, missing = result.stdout.splitlines()
    assert Path(folder) == tmp_path / "addon" / "shaders"
    assert "no bench shaders" in missing


def test_the_gpu_path_imports_nothing_of_the_reference():
    script = ("import sys, core.gpu.raycaster, core.shaders\n"
              "print(sorted(m for m in sys.modules if m == 'core.reference' or m.startswith('core.bench')))")
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_declared_uniforms_name_struct_members_arrays_and_lists():
    text = ("struct S { float a; vec4 b[4]; };\n// uniform float u_commented;\n"
            "uniform S u_s;\nuniform vec2 u_x, u_y[3];\n  uniform sampler3D u_volume; // a comment\n")
    assert declared_uniforms(text) == {"u_s.a", "u_s.b", "u_x", "u_y", "u_volume"}


def test_every_sampler_has_its_own_unit():
    samplers = set()
    for path in [*SHADER_DIR.glob("*.glsl"), *BENCH_SHADERS.glob("*.glsl")]:
        samplers.update(re.findall(r"^uniform [iu]?sampler\w+ (\w+);", path.read_text(), re.MULTILINE))
    assert samplers == set(TEXTURE_UNITS)
    assert len(set(TEXTURE_UNITS.values())) == len(TEXTURE_UNITS)


def test_uniforms_a_variant_dropped_are_skipped_and_misspelt_ones_raise(gl):
    settings = RenderSettings()
    unlit = gl.programs.get("raycast", raycast_defines(settings))
    # declared in the source (reconstruct.glsl, lit.glsl) but unused by the unlit trilinear variant
    assert "u_gradient_zero" not in unlit.gl and "u_lighting.ambient" not in unlit.gl
    set_uniforms(unlit, {"u_gradient_zero": 0.5, "u_lighting.ambient": 0.1, "u_termination": 0.9})
    assert unlit.gl["u_termination"].value == pytest.approx(0.9)
    for name in ("u_temination", "u_lighting.ambeint", "termination"):
        with pytest.raises(ValueError, match=f"declares no uniform '{re.escape(name)}'"):
            set_uniforms(unlit, {name: 1.0})
    with pytest.raises(ValueError, match="declares no uniform 'u_subpixels'"):
        write_uniform(unlit, "u_subpixels", [[0.0, 0.0]])
    lit = gl.programs.get("raycast", variant_defines(raycast_defines(settings), Shading(model="phong"), "linear"))
    assert "u_lighting.ambient" in lit.gl
    with pytest.raises(ValueError, match="u_lighting.ambeint"):
        set_uniforms(lit, {"u_lighting.ambeint": 0.1})
    for program in (unlit, lit, gl.programs.get("preintegrate")):
        for name, unit in TEXTURE_UNITS.items():
            if name in program.gl:
                assert program.gl[name].value == unit, name


def write(directory, files: dict[str, str]):
    for name, text in files.items():
        (directory / name).write_text(text)


def test_include_errors_name_the_file_and_line(tmp_path):
    write(tmp_path, {"a.glsl": "// a\n#include \"b.glsl\"\n", "b.glsl": "\n\n#include \"a.glsl\"\n",
                     "c.glsl": "#include \"missing.glsl\"\n"})
    with pytest.raises(VolRayError, match=r"b\.glsl:3: #include cycle a\.glsl -> b\.glsl -> a\.glsl"):
        compose("a", "fragment", folders=(tmp_path,))
    with pytest.raises(VolRayError, match=r"c\.glsl:1: .*missing\.glsl"):
        compose("c", "fragment", folders=(tmp_path,))
    chain = {f"d{i}.glsl": f'#include "d{i + 1}.glsl"\n' for i in range(12)} | {"d12.glsl": "\n"}
    write(tmp_path, chain)
    with pytest.raises(VolRayError, match="deeper than"):
        compose("d0", "fragment", folders=(tmp_path,))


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
    vertex, fragment = (compose("prog", stage, folders=(tmp_path,)) for stage in STAGES)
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
