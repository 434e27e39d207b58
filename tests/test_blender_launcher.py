"""tools/blender, the ``blender`` of the farm tests and of BAT: Blender's command line over a
bpy-only Python. Its frame ranges are checked in this process; the rest runs it (a second or
two a call) with its Blender user folder in a temporary directory."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import farm  # noqa: E402

LAUNCHER = farm.launcher()

SCENES = """
import bpy
camera = bpy.data.objects["Camera"]
for name, width in (("Scene", 24), ("Other", 16), ("No camera", 8)):
    scene = bpy.data.scenes.get(name) or bpy.data.scenes.new(name)
    if name == "Other":
        scene.collection.objects.link(camera)
        scene.camera = camera
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = width, 12
    scene.render.resolution_percentage = 100
    scene.frame_start, scene.frame_end = 1, 4
bpy.ops.wm.save_as_mainfile(filepath={path!r})
"""


@pytest.mark.parametrize(("spec", "ranges"), [
    ("3", [(3, 3)]), ("2..5", [(2, 5)]), ("1,4..6", [(1, 1), (4, 6)]), ("+1", [(11, 11)]), ("-1", [(29, 29)]),
    ("+0..-0", [(10, 30)]),
])
def test_render_frame_ranges_read_as_blender_reads_them(spec, ranges):
    assert LAUNCHER.frames_of(spec, 10, 30) == ranges


@pytest.mark.parametrize("spec", ["", "a", "1..x", ",,"])
def test_a_bad_frame_range_is_an_error(spec):
    with pytest.raises(LAUNCHER.LaunchError, match="--render-frame"):
        LAUNCHER.frames_of(spec, 1, 10)


@pytest.fixture(scope="module")
def user(tmp_path_factory):
    return tmp_path_factory.mktemp("blender-user")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory, user):
    path = tmp_path_factory.mktemp("launcher") / "two scenes.blend"
    made = farm.run_blender("-b", "--factory-startup", "--python-exit-code", "1", "--python-expr",
                            SCENES.format(path=str(path)), user=user)
    assert made.returncode == 0 and path.is_file(), made.stdout + made.stderr
    return path


def test_version(user):
    result = farm.run_blender("--version", user=user)
    assert result.returncode == 0 and result.stdout.startswith(f"Blender {farm.line_name()}."), result.stdout


def test_renders_frames_printing_saved_and_time_lines(scenes, user, tmp_path):
    result = farm.run_blender("-b", "-y", str(scenes), "-o", str(tmp_path / "f_######"), "-F", "PNG",
                              "--render-frame", "2..3", user=user)
    assert result.returncode == 0, result.stdout + result.stderr
    for frame in (2, 3):
        assert f"Saved: '{tmp_path / f'f_{frame:06d}.png'}'" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f_000002.png", "f_000003.png"]
    times = [line for line in result.stdout.splitlines() if line.startswith("Time: ")]
    assert len(times) == 2 and all("(Saving: " in line for line in times)  # Flamenco counts frames by them


def test_arguments_act_in_order_and_scene_picks_the_scene(scenes, user, tmp_path):
    result = farm.run_blender(
        "-b", "--python-expr", "import bpy; print('before', repr(bpy.data.filepath))", str(scenes),
        "--python-expr", "import bpy; print('after', repr(bpy.data.filepath))", "--scene", "Other",
        "--python-expr", "import bpy; print('scene', bpy.context.scene.name, bpy.context.scene.render.resolution_x)",
        "-o", str(tmp_path / "o_#"), "-F", "OPEN_EXR", "-a", user=user)
    assert result.returncode == 0, result.stdout + result.stderr
    said = [line for line in result.stdout.splitlines() if line.startswith(("before ", "after ", "scene "))]
    assert said == ["before ''", f"after {str(scenes)!r}", "scene Other 16"], result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"o_{n}.exr" for n in range(1, 5)]


def test_a_failed_render_is_printed_and_blender_goes_on_to_exit_0(scenes, user, tmp_path):
    """As Blender's --render-frame: the error is printed, nothing is written, the next
    frames and arguments are handled (so an add-on must fail a farm's frame itself)."""
    result = farm.run_blender("-b", str(scenes), "--scene", "No camera", "-o", str(tmp_path / "#"), "-f", "1,2",
                              "--python-expr", "print('went on')", user=user)
    assert result.returncode == 0 and "went on" in result.stdout, result.stdout + result.stderr
    assert result.stderr.count("Error: Cannot render, no camera") == 2 and not list(tmp_path.iterdir())


def test_arguments_after_double_dash_are_the_scripts(user, tmp_path):
    script = tmp_path / "args.py"
    script.write_text("import sys\nprint('ARGS', sys.argv[sys.argv.index('--') + 1:], __name__)\n")
    result = farm.run_blender("-b", "-P", str(script), "--", "-f", "1", "x.blend", user=user)
    assert result.returncode == 0 and "ARGS ['-f', '1', 'x.blend'] __main__" in result.stdout, result.stdout


def test_python_errors_exit_with_the_python_exit_code_once_given(user):
    failing = ("--python-expr", "raise ValueError('broken')", "--python-expr", "print('went on')")
    default = farm.run_blender("-b", *failing, user=user)
    assert default.returncode == 0 and "went on" in default.stdout and "ValueError: broken" in default.stderr
    coded = farm.run_blender("-b", "--python-exit-code", "7", *failing, user=user)
    assert coded.returncode == 7 and "went on" not in coded.stdout


@pytest.mark.parametrize(("args", "message"), [
    (("-b", "missing.blend"), "Cannot read file"),
    (("-b", "--no-such-option"), "unknown argument '--no-such-option'"),
    (("-b", "--render-frame"), "--render-frame needs a value"),
    (("-b", "--scene", "Nowhere"), "no scene 'Nowhere'"),
    (("-b", "-F", "GIF"), "--render-format 'GIF'"),
])
def test_what_blender_stops_at_exits_1_naming_it(user, args, message):
    result = farm.run_blender(*args, user=user)
    assert result.returncode == 1 and message in result.stderr, result.stdout + result.stderr


def test_the_user_folders_extensions_are_enabled_unless_factory_startup(user, tmp_path):
    farm.install_extension(farm.extension_zip(), tmp_path)
    probe = "import bpy; print('VOLRAY', hasattr(bpy.types.Object, 'volray'))"
    assert "VOLRAY True" in farm.run_blender("-b", "--python-expr", probe, user=tmp_path).stdout
    assert "VOLRAY False" in farm.run_blender("-b", "--factory-startup", "--python-expr", probe, user=tmp_path).stdout
