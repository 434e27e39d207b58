"""Blender quits cleanly: a child process of this Blender that loads a saved .blend, draws the
overlay into a GPUOffScreen and/or renders an animation (what ``blender -b file.blend -a`` does),
then returns normally, exits 0 within EXIT_SECONDS of its last frame with nothing on stderr.

Run as a script, this file is that child: ``python case_exit.py USER BLEND CASE`` with the
extension installed in the Blender user folder USER; it prints what it did as one JSON line.

The bpy module of Blender 4.2 itself ends with SIGSEGV in any process that registered a Python
property callback (as every add-on does), VolRay or not: there Blender's exit runs only when the
bpy C module is collected, which such a callback prevents, and its C++ static destructors then
call into the finished interpreter. The Blender executable exits through its own main loop. So
the child's exit status must be what a child without VolRay gets (CONTROL): 0 from 4.5 on.
"""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EXIT_SECONDS = 2.0  # from the last frame written to the process's end
SIZE = (32, 24)
# what each child does: draw the overlay (a viewport session), render the animation with an engine
CASES = {"viewport": (True, None), "volray": (True, "VOLRAY"), "cycles": (False, "CYCLES"), "busy": (True, None)}
JOB_SECONDS = 1.0  # "busy": a GL job still running this long when the script returns
MARK = "VOLRAY-EXIT-CASE "
# a process that registers (and unregisters) one property with an update callback, without VolRay
CONTROL = """
import bpy
def changed(self, context):
    pass
group = type("Control", (bpy.types.PropertyGroup,), {"__annotations__": {"x": bpy.props.FloatProperty(update=changed)}})
bpy.utils.register_class(group)
bpy.utils.unregister_class(group)
"""
SIGSEGV = -11
# Blender's own start-up noise on a headless EGL, on every run with or without the extension
BLENDER_NOISE = ("EGL_BAD_MATCH",)


def _child(user: Path, blend: str, case: str) -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    import blender_session

    blender_session.start(user)
    import addon_utils
    import bpy
    import gpu

    sys.path.insert(0, str(blender_session.extension_site(user)))  # the extension's wheels
    volray = addon_utils.enable(blender_session.MODULE, default_set=True, handle_error=None)
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene, (viewport, engine) = bpy.context.scene, CASES[case]
    report = {"problems": None, "result": None, "last_frame": None}
    if viewport:
        obj = next(o for o in scene.objects if volray.addon.objects.is_volume(o))
        view = scene.camera.matrix_world.inverted()
        projection = scene.camera.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=SIZE[0], y=SIZE[1])
        offscreen = gpu.types.GPUOffScreen(*SIZE)
        with offscreen.bind():
            gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            report["problems"] = volray.addon.overlay.draw_volumes([(obj, obj.matrix_world)], view, projection, SIZE)
        offscreen.free()
    if engine is not None:
        scene.render.engine = engine

        def written(*_args) -> None:
            report["last_frame"] = time.time()

        bpy.app.handlers.render_write.append(written)
        report["result"] = sorted(bpy.ops.render.render(animation=True))
    report["gl_frames"] = volray.addon.worker.stats().get("frames", 0)
    if case == "busy":  # as a render thread still waiting for the GL thread while Blender quits
        def job(worker) -> None:
            time.sleep(JOB_SECONDS)
            worker.raycaster()
            (Path(blend).parent / "job-finished").touch()

        threading.Thread(target=volray.addon.worker.call, args=(job,), daemon=True).start()
        time.sleep(0.1)  # the job has started
    report["done"] = time.time()
    print(MARK + json.dumps(report), flush=True)


def _scene(volray, tmp_path):
    """A saved .blend: a built-in volume in the default scene, two small frames."""
    import bpy

    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = *SIZE, 100
    scene.frame_start, scene.frame_end = 1, 2
    scene.cycles.samples, scene.cycles.use_denoising = 2, False
    scene.render.filepath = str(tmp_path / "frames" / "f")
    volray.addon.api.add_builtin("tori").volray.samples = 64
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    return blend


def run_child(user: Path, blend: Path, case: str) -> tuple[subprocess.CompletedProcess, float]:
    """The child's result, and the time it ended (time.time())."""
    result = subprocess.run([sys.executable, __file__, str(user), str(blend), case], capture_output=True,
                            text=True, timeout=600)
    return result, time.time()


def control_status() -> int:
    """The exit status of CONTROL in this Blender."""
    return subprocess.run([sys.executable, "-c", CONTROL], capture_output=True, timeout=600).returncode


def stderr_lines(result: subprocess.CompletedProcess) -> list[str]:
    return [line for line in result.stderr.splitlines() if not any(n in line for n in BLENDER_NOISE)]


def _test(volray, tmp_path, case):
    import bpy_harness

    blend = _scene(volray, tmp_path)
    result, ended = run_child(bpy_harness.USER, blend, case)
    output = result.stdout + result.stderr
    assert result.returncode == control_status(), output  # 0 but in bpy 4.2 (see the module's text)
    assert stderr_lines(result) == [], output
    report = json.loads(next(line for line in result.stdout.splitlines() if line.startswith(MARK))[len(MARK):])
    assert report["gl_frames"] > 0, output  # the GL thread ran: its context was made and had to go
    assert ended - report["done"] < EXIT_SECONDS + (JOB_SECONDS if case == "busy" else 0), output
    if case == "busy":  # the job ran to its end before the context went
        assert (blend.parent / "job-finished").is_file(), output
    viewport, engine = CASES[case]
    if viewport:
        assert report["problems"] == [], output
    if engine is not None:
        assert report["result"] == ["FINISHED"], output
        assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["f0001.png", "f0002.png"]
        assert ended - report["last_frame"] < EXIT_SECONDS, output
    print(f"{case}: the process ended {ended - report['done']:.2f} s after the script" +
          (f", {ended - report['last_frame']:.2f} s after its last frame" if engine else ""))


def test_blender_without_volray_exits_cleanly_but_in_bpy_4_2():
    import blender_lines
    import bpy

    known = blender_lines.of_version(bpy.app.version)
    assert control_status() == (SIGSEGV if known is not None and known.module_crashes_at_exit else 0)


def test_a_viewport_session_quits_cleanly(volray, tmp_path):
    _test(volray, tmp_path, "viewport")


def test_a_volray_animation_after_a_viewport_session_quits_cleanly(volray, tmp_path):
    _test(volray, tmp_path, "volray")


def test_a_cycles_composite_animation_quits_cleanly(volray, tmp_path):
    _test(volray, tmp_path, "cycles")


def test_a_gl_job_running_as_the_script_returns_finishes_before_the_context_goes(volray, tmp_path):
    _test(volray, tmp_path, "busy")


if __name__ == "__main__":
    _child(Path(sys.argv[1]), sys.argv[2], sys.argv[3])
