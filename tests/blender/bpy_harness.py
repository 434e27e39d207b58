"""pytest plugin for the Blender cases (``-p bpy_harness``), run by tests/test_addon.py in a
process of their own: bpy may be imported once per process, and Blender's GL context must
not meet the other tests' session context.

Before bpy is imported, Blender's user folders go to a temporary directory; the built
extension zip (VOLRAY_TEST_ZIP, else built now) is installed and enabled once per session;
every test starts and ends with a fresh scene.
"""

import os
import shutil
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import blender_lines  # noqa: E402
import blender_session  # noqa: E402

USER = blender_session.start()  # before bpy is imported anywhere
MODULE = blender_session.MODULE
EXTENSION_SITE = blender_session.extension_site(USER)

import bpy  # noqa: E402

_RUNNING_LINE = blender_lines.of_version(bpy.app.version)
# how a child process of this bpy that did everything right ends (blender_lines.Line)
CLEAN_EXIT_STATUS = -signal.SIGSEGV if _RUNNING_LINE is not None and _RUNNING_LINE.module_crashes_at_exit else 0
_exit_status: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _exit_status.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    shutil.rmtree(USER, ignore_errors=True)
    if _exit_status:  # this bpy module's own crash at exit (blender_lines.Line) would replace it
        blender_session.end(_exit_status[-1])


def engine_id(name: str) -> str:
    """Blender's identifier of a render engine, ``EEVEE`` included: BLENDER_EEVEE_NEXT in
    4.2-4.5, BLENDER_EEVEE from 5.0 (read from the enum, not from the version)."""
    if name != "EEVEE":
        return name
    items = bpy.context.scene.render.bl_rna.properties["engine"].enum_items
    return next(e for e in ("BLENDER_EEVEE", "BLENDER_EEVEE_NEXT") if e in items)


@pytest.fixture(scope="session")
def volray():
    """The installed, enabled extension package (bl_ext.user_default.volray)."""
    assert "moderngl" not in sys.modules  # so the wheels the extension brought are the ones used
    zip_path = os.environ.get("VOLRAY_TEST_ZIP")
    return blender_session.install(Path(zip_path) if zip_path else None, user=USER)


@pytest.fixture(autouse=True)
def fresh_scene(volray):
    bpy.ops.wm.read_homefile(app_template="")
    yield
    bpy.ops.wm.read_homefile(app_template="")


@pytest.fixture
def core_render(volray):
    """The core's own image: Raycaster.render on the add-on's GL thread (the only thread here
    that may own a standalone context without unbinding Blender's)."""

    def render(volume, tf, camera, size, settings=None, depth=None, window=None):
        settings = settings or volray.core.RenderSettings()
        return volray.addon.worker.call(
            lambda w: w.raycaster().render(volume, tf, camera, size, settings, depth, window))

    return render


@pytest.fixture
def raw_volume(tmp_path, volray):
    """A 48 x 32 x 24 uint8 raw file with a blob off-centre in x, y and z (so a flipped axis
    shows), and its Volume as the core reads it."""
    import numpy as np

    w, h, d = 48, 32, 24
    z, y, x = np.meshgrid(np.linspace(0, 1, d), np.linspace(0, 1, h), np.linspace(0, 1, w), indexing="ij")
    blob = np.exp(-((x - 0.7) ** 2 + (y - 0.35) ** 2 + (z - 0.6) ** 2) / 0.04)
    shell = np.exp(-((x - 0.3) ** 2 + (y - 0.6) ** 2 + (z - 0.4) ** 2) / 0.01)
    data = np.clip(255 * np.maximum(blob, 0.8 * shell), 0, 255).astype(np.uint8)
    path = tmp_path / "data" / "blob.raw"
    path.parent.mkdir()
    data.tofile(path)
    return path, volray.core.open_volume(path, dims=(w, h, d), dtype="uint8")


def view_matrices(volray, eye=(1.6, -2.4, 1.2), target=(0.0, 0.0, 0.0), fov_y=35.0, aspect=1.0):
    """(view, projection) as mathutils matrices, the way a 3D view or camera hands them over."""
    from mathutils import Matrix

    from_core = volray.core.camera
    view = from_core.look_at(eye, target, (0.0, 0.0, 1.0))
    projection = from_core.perspective(fov_y, aspect, 0.01, 100.0)
    return Matrix(view.tolist()), Matrix(projection.tolist())


def render_view(volray, obj, size):
    """``obj`` rendered by api.render from the default view_matrices, at ``size``."""
    view, projection = view_matrices(volray)
    return volray.addon.api.render(obj, view, projection, size)


def core_camera(volray, obj, view, projection):
    """The core camera of a view of ``obj``, built without the add-on: world <- object <- box,
    where the box [0, e] sits centred on the origin, longest side box_size."""
    import numpy as np

    volume = volray.addon.api.volume_of(obj)
    longest = obj.volray.box_size
    box_to_local = np.eye(4)
    box_to_local[:3, :3] *= longest
    box_to_local[:3, 3] = -volume.extent * longest / 2
    return volray.core.Camera.from_matrices(np.array(view) @ np.array(obj.matrix_world) @ box_to_local,
                                            np.array(projection))


def read_color(volray, framebuffer, size):
    """The framebuffer's float RGBA pixels (H, W, 4), row 0 at the top. Read through the add-on's
    buffer_array: before Blender 5.2 ``np.array`` of a gpu Buffer scrambles its pixels."""
    w, h = size
    pixels = framebuffer.read_color(0, 0, w, h, 4, 0, "FLOAT")
    return volray.addon.meshes.buffer_array(pixels, (h, w, 4))[::-1].copy()


def read_depth(volray, framebuffer, size):
    """The framebuffer's window depth (H, W), row 0 at the top (see read_color)."""
    w, h = size
    return volray.addon.meshes.buffer_array(framebuffer.read_depth(0, 0, w, h), (h, w))[::-1].copy()


def read_image(path):
    """An image file's float pixels (H, W, 4), row 0 at the top, as Blender loads it."""
    import numpy as np

    image = bpy.data.images.load(str(path))
    pixels = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(pixels)
    out = pixels.reshape(image.size[1], image.size[0], 4)[::-1].copy()
    bpy.data.images.remove(image)
    return out


class RecordingLayout:
    """A UILayout stand-in for drawing panels without a window: records every call, and
    sub-layouts record into the same list."""

    def __init__(self, calls: list):
        self.calls = calls

    def __getattr__(self, name):
        def call(*args, **options):
            self.calls.append((name, args, options))
            return RecordingLayout(self.calls)

        return call
