"""Section 6: a peer on the same machine. VTK's GPU ray caster (vtkOpenGLGPUVolumeRayCastMapper,
post-classification with opacity correction) on the same volume, camera, image size and
sample distance, with the equivalent transfer function, timed and compared with our reference
(``run``); and the side-by-side of section 8 (``run_versus``): VTK, our post and preint at its
settings on Bucky (dense) and Daisy (our skipping off and on), and ours with every sample
fetched against the fetch-only ceiling, all in one interleaved run.

VTK runs in one child process for the whole section (:class:`VTKProcess`): VTK makes its own GL
context current, which must not happen under our moderngl context, and a crash in VTK's GL
setup must not end the bench. Its frames are timed there, one per request, so that they
interleave round-robin with ours (core/bench/timing.py's ``time_rounds``).

VTK is a benchmark extra (requirements-bench.txt), never a runtime dependency: it is imported
here only, lazily, and the section records why it was skipped when it cannot run. Headless,
VTK >= 9.4 picks its EGL render window by itself when there is no X display (it tries X
first and logs a warning); VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow makes it go to EGL
directly, which is what runs on llvmpipe here.
"""

from __future__ import annotations

import os
import time
from multiprocessing import get_context

import numpy as np

from ..request import make_request
from ..settings import RenderSettings
from .ceiling import ceiling_frame, fetch_count
from .config import PAPER_SAMPLES, VERSUS_TERMINATION, side_by_side_settings
from .context import BenchContext
from .instrumentation import FETCHES, work_counts
from .metrics import psnr, rmse
from .modes import exact_settings
from .references import RefJob
from .results import Peer, PeerRow, SkippedDataset, SkippedSection, Status, Versus, VersusRow
from .timing import FrameJob, frame_of, time_rounds

PEER_DATASETS = ("bucky", "engine", "orange", "daisy")  # the first present is used
SAMPLES = PAPER_SAMPLES  # rays=1: sample distance = diagonal / SAMPLES, the paper's budget per pixel
# the side-by-side's scenes: (dataset, our empty skipping); Bucky is dense, Daisy mostly empty
VERSUS_SCENES = (("bucky", False), ("daisy", False), ("daisy", True))
VERSUS_CLASSIFICATIONS = ("post", "preint")
ANSWER_TIMEOUT_S = 600.0  # one VTK request (a scene's set-up, a frame) taking longer has hung


def import_vtk():
    """VTK's modules, or raise ImportError with the reason."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401  (registers the GPU mapper)
    from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkRenderingCore, vtkRenderingVolume
    from vtkmodules.util import numpy_support

    return vtkCommonCore, vtkCommonDataModel, vtkRenderingCore, vtkRenderingVolume, numpy_support


class VTKScene:
    """One VTK render window showing ``volume`` as our renderer does."""

    def __init__(self, volume, tf, camera, size: tuple[int, int], sample_distance: float,
                 count_samples: bool = False) -> None:
        core, data_model, rendering, rendering_volume, ns = import_vtk()
        import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (the OpenGL render window)

        self.version = core.vtkVersion.GetVTKVersion()
        self._ns = ns
        width, height = size
        self.size = size
        # VTK puts samples on points and renders their hull; our texels are cells of the box
        # [0, extent], reconstructed with clamp-to-edge out to its faces. Points at the cell
        # centres give the same trilinear field inside; one edge-replicated layer of points all
        # round (the clamp) and cropping to [0, extent] give the same field out to the faces.
        dims = np.asarray(volume.dims)
        spacing = np.asarray(volume.extent) / dims
        padded = np.pad(np.asarray(volume.data), 1, mode="edge")  # (nz, ny, nx): x fastest, as VTK
        image = data_model.vtkImageData()
        image.SetDimensions(*(int(n) + 2 for n in dims))
        image.SetSpacing(*spacing)
        image.SetOrigin(*(-0.5 * spacing))
        self._scalars = ns.numpy_to_vtk(padded.reshape(-1), deep=True)
        image.GetPointData().SetScalars(self._scalars)

        lo, hi = volume.window
        colour = rendering.vtkColorTransferFunction()
        opacity = data_model.vtkPiecewiseFunction()
        for p in tf.points:
            value = lo + p.s * (hi - lo)
            colour.AddRGBPoint(value, *p.color)
            opacity.AddPoint(value, p.alpha)
        prop = rendering.vtkVolumeProperty()
        prop.SetColor(colour)
        prop.SetScalarOpacity(opacity)
        prop.SetInterpolationTypeToLinear()
        prop.ShadeOff()
        # alpha is opacity per unit length: VTK's opacity correction is 1 - (1 - a)^(d / unit),
        # exactly our 1 - exp(-tau d) with tau = -ln(1 - a) / unit
        prop.SetScalarOpacityUnitDistance(tf.resolve_unit(volume.default_unit))

        mapper = rendering_volume.vtkGPUVolumeRayCastMapper()
        mapper.SetInputData(image)
        mapper.AutoAdjustSampleDistancesOff()
        mapper.SetSampleDistance(float(sample_distance))
        mapper.SetBlendModeToComposite()
        for axis in range(3):  # clip to our box (the mapper's cropping planes did not, on 9.7)
            for origin, normal in ((0.0, 1.0), (float(volume.extent[axis]), -1.0)):
                plane = data_model.vtkPlane()
                o, nrm = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
                o[axis], nrm[axis] = origin, normal
                plane.SetOrigin(*o)
                plane.SetNormal(*nrm)
                mapper.AddClippingPlane(plane)
        actor = rendering.vtkVolume()
        actor.SetMapper(mapper)
        actor.SetProperty(prop)
        if count_samples:
            count_shader(actor.GetShaderProperty())

        renderer = rendering.vtkRenderer()
        renderer.AddVolume(actor)
        renderer.SetBackground(0.0, 0.0, 0.0)
        renderer.SetBackgroundAlpha(0.0)
        window = rendering.vtkRenderWindow()
        window.SetOffScreenRendering(1)
        window.SetAlphaBitPlanes(1)
        window.SetMultiSamples(0)
        window.AddRenderer(renderer)
        window.SetSize(width, height)
        cam = renderer.GetActiveCamera()
        cam.SetPosition(*camera.eye)
        cam.SetFocalPoint(*camera.target)
        cam.SetViewUp(*camera.up)
        cam.SetViewAngle(camera.fov_y)
        distance = float(np.linalg.norm(np.asarray(camera.eye) - np.asarray(camera.target)))
        cam.SetClippingRange(max(distance - 2.0, 1e-3), distance + 2.0)
        self.window, self.renderer, self.mapper = window, renderer, mapper
        self.window_class = window.GetClassName()

    def frame_ms(self) -> float:
        start = time.perf_counter()
        self.window.Render()
        self.window.WaitForCompletion()  # glFinish: llvmpipe renders asynchronously
        return (time.perf_counter() - start) * 1e3

    def frame_read_ms(self) -> float:
        """A frame and its RGBA float readback, timed together."""
        start = time.perf_counter()
        self.window.Render()
        self.window.WaitForCompletion()
        self.read()
        return (time.perf_counter() - start) * 1e3

    def read(self) -> np.ndarray:
        """Premultiplied RGBA (the colour composited over black), row 0 at the top."""
        from vtkmodules.vtkCommonCore import vtkFloatArray

        width, height = self.size
        out = vtkFloatArray()
        self.window.GetRGBAPixelData(0, 0, width - 1, height - 1, 0, out)
        pixels = self._ns.vtk_to_numpy(out).reshape(height, width, 4)
        return pixels[::-1].astype(np.float64)

    def read_counts(self) -> np.ndarray:
        """Per pixel (H, W) the samples its ray took, from a scene built with ``count_samples``;
        row 0 at the top."""
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray

        width, height = self.size
        self.window.Render()
        out = vtkUnsignedCharArray()
        self.window.GetRGBACharPixelData(0, 0, width - 1, height - 1, 0, out)
        pixels = self._ns.vtk_to_numpy(out).reshape(height, width, 4).astype(np.int64)
        return (pixels[..., 0] + COUNT_BASE * pixels[..., 1])[::-1]

    def renderer_string(self) -> str:
        caps = self.window.ReportCapabilities() or ""
        for line in caps.splitlines():
            if "renderer" in line.lower():
                return line.split(":", 1)[-1].strip()
        return "unknown"

    def release(self) -> None:
        self.window.Finalize()


COUNT_BASE = 256  # the count's low byte in red, its high byte in green: up to 65535 samples a ray
# VTK's ray-cast loop (raycasterfs.glsl) runs //VTK::Base::Impl once per sample it takes, after
# the ray's entry and exit are clipped to the box and before its early-termination test; the
# count replaces the colour at the end (after VTK's own output), alpha 1 so blending keeps it.
COUNT_REPLACEMENTS = (
    ("//VTK::Base::Dec", "//VTK::Base::Dec\nint g_countedSamples = 0;"),
    ("//VTK::Base::Impl", "//VTK::Base::Impl\n    g_countedSamples++;"),
    ("//VTK::RenderToImage::Exit",
     "//VTK::RenderToImage::Exit\n  gl_FragData[0] = vec4(mod(float(g_countedSamples), 256.0) / 255.0, "
     "floor(float(g_countedSamples) / 256.0) / 255.0, 0.0, 1.0);"),
)


def count_shader(shader_property) -> None:
    """Makes a volume's GPU ray caster write, instead of its colour, how many samples each ray
    took (decoded by VTKScene.read_counts). Each replacement keeps its tag and runs before
    the mapper's own, which then still fill the tag in."""
    for tag, code in COUNT_REPLACEMENTS:
        shader_property.AddFragmentShaderReplacement(tag, True, code, False)


class VTKError(RuntimeError):
    """VTK could not do what was asked in its process (or the process ended)."""


def _serve(conn) -> None:
    """The child process: VTK scenes by name, one request at a time."""
    scenes: dict[str, VTKScene] = {}
    while (request := conn.recv()) is not None:
        command, name, *args = request
        try:
            if command == "open":
                scene = scenes[name] = VTKScene(*args)
                scene.frame_ms()  # its first frame compiles the shaders
                answer = {"vtk_version": scene.version, "vtk_window": scene.window_class,
                          "vtk_renderer": scene.renderer_string()}
            elif command == "count":
                scene = VTKScene(*args, count_samples=True)
                answer = scene.read_counts()
                scene.release()
            elif command == "close":
                answer = scenes.pop(name).release()
            elif command == "frame":
                answer = scenes[name].frame_ms()
            elif command == "frame_read":
                answer = scenes[name].frame_read_ms()
            else:  # "read"
                answer = scenes[name].read()
            conn.send(("ok", answer))
        except Exception as e:  # reported to the parent, which decides
            conn.send(("error", f"{type(e).__name__}: {e}"))
    for scene in scenes.values():
        scene.release()


class VTKProcess:
    """VTK in its own process for the length of a ``with`` block."""

    def __enter__(self) -> VTKProcess:
        mp = get_context("spawn")
        self._conn, child = mp.Pipe()
        self._process = mp.Process(target=_serve, args=(child,), daemon=True)
        self._process.start()
        child.close()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._process.join(10)
        if self._process.is_alive():
            self._process.terminate()
        self._conn.close()

    def _call(self, *request):
        self._conn.send(request)
        if not self._conn.poll(ANSWER_TIMEOUT_S):
            raise VTKError(f"no answer to {request[0]} in {ANSWER_TIMEOUT_S:.0f} s")
        try:
            status, answer = self._conn.recv()
        except EOFError:
            self._process.join(5)
            raise VTKError(f"the VTK process ended (exit code {self._process.exitcode})") from None
        if status == "error":
            raise VTKError(answer)
        return answer

    def open(self, name: str, volume, tf, camera, size: tuple[int, int], sample_distance: float) -> dict:
        """Sets up scene ``name`` and draws its first frame; VTK's version, window and renderer."""
        return self._call("open", name, volume, tf, camera, tuple(size), float(sample_distance))

    def frame(self, name: str) -> float:
        return self._call("frame", name)

    def close(self, name: str) -> None:
        """Releases scene ``name`` and its window."""
        self._call("close", name)

    def frame_read(self, name: str) -> float:
        return self._call("frame_read", name)

    def counts(self, volume, tf, camera, size: tuple[int, int], sample_distance: float) -> np.ndarray:
        """Per pixel (H, W) the samples VTK's ray took, drawn by a counting scene of its own."""
        return self._call("count", "", volume, tf, camera, tuple(size), float(sample_distance))

    def read(self, name: str) -> np.ndarray:
        return self._call("read", name)


def vtk_missing(ctx: BenchContext) -> str | None:
    """Why VTK cannot be the peer in this run, or None."""
    if not ctx.config.peer:
        return "disabled for this run (--no-peer)"
    from importlib.util import find_spec

    if find_spec("vtkmodules") is None:  # VTK itself is imported in the child process only
        return "VTK is not installed; pip install -r requirements-bench.txt"
    return None


def run(ctx: BenchContext) -> Peer | SkippedSection:
    cfg = ctx.config
    missing = vtk_missing(ctx)
    if missing:
        return SkippedSection(reason=missing)
    ds = next((d for k in PEER_DATASETS if (d := ctx.dataset(k)) is not None), None)
    if ds is None:
        return SkippedSection(reason="no dataset available")
    settings = {c: exact_settings(c, "exp", SAMPLES, termination=0.99) for c in ("post", "preint")}
    step = settings["post"].step(ds.volume.diagonal)
    reference = ctx.refs.get(RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size))
    out = Peer(dataset=ds.spec.key, title=ds.spec.title, samples=SAMPLES, sample_distance=step,
               error_size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size), repeats=cfg.table1_repeats,
               rows=[])
    fbo = ctx.raycaster.target(cfg.timing_size)
    jobs = {c: frame_of(ctx.raycaster, fbo, FrameJob(c, ds.volume, ds.tf, ds.camera, s)) for c, s in settings.items()}
    with VTKProcess() as vtk, ctx.progress(len(jobs) + 1, "VTK peer") as bar:
        try:
            vtk.open("error", ds.volume, ds.tf, ds.camera, tuple(cfg.accuracy_size), step)
            vtk_image = vtk.read("error")
            info = vtk.open("timing", ds.volume, ds.tf, ds.camera, tuple(cfg.timing_size), step)
        except VTKError as e:  # a VTK without a working offscreen GL: say exactly what failed
            out.status, out.reason = Status.SKIPPED, f"VTK could not render here: {e}"
            return out
        timings = time_rounds({"vtk": lambda: vtk.frame("timing"), **jobs}, cfg.table1_repeats, cfg.warmup)
        bar.update(len(jobs) + 1)
    out.vtk_version, out.vtk_window, out.vtk_renderer = info["vtk_version"], info["vtk_window"], info["vtk_renderer"]
    out.rows.append(_row("VTK GPU ray caster (post-classification)", vtk_image, reference, timings["vtk"].median_ms))
    images = {"reference": reference, "VTK": vtk_image}
    for c, s in settings.items():
        image = ctx.raycaster.render(ds.volume, ds.tf, ds.camera, cfg.accuracy_size, s)
        images[f"VolRay {c}"] = image
        out.rows.append(_row(f"VolRay {c}", image, reference, timings[c].median_ms))
    out.vtk_alpha_valid = bool(np.abs(vtk_image[..., 3] - reference[..., 3]).mean() < 0.1)
    out.images = images  # for the chart; not in the JSON
    return out


def _row(name: str, image: np.ndarray, reference: np.ndarray, frame_ms: float) -> PeerRow:
    e_rgb = rmse(image, reference, slice(0, 3))
    e_rgba = rmse(image, reference)
    return PeerRow(renderer=name, frame_ms=frame_ms, rmse_rgb=e_rgb, psnr_rgb=psnr(e_rgb), rmse_rgba=e_rgba,
                   psnr_rgba=psnr(e_rgba))


# -- the side-by-side -----------------------------------------------------------------------
def versus_settings(classification: str, skipping: bool) -> RenderSettings:
    """The side-by-side's settings: one unjittered ray, SAMPLES along the diagonal, early termination."""
    return side_by_side_settings(classification, skipping)


def every_fetch(classification: str) -> RenderSettings:
    """The side-by-side's rays with nothing that skips a fetch: what the ceiling program fetches."""
    return side_by_side_settings(classification, empty_skipping=False, termination=1.0)


VERSUS_TEXT = (f"1 ray per pixel (no jitter), {SAMPLES} samples along the diagonal, FTB, early termination at "
               f"{VERSUS_TERMINATION}, no coherence, perspective")


def counted_samples(rc, dataset, settings: RenderSettings, size: tuple[int, int]) -> int:
    """The volume fetches of our frame over the image (the COUNT_WORK build)."""
    request = make_request(dataset.volume, dataset.tf, dataset.camera, settings)
    return int(work_counts(rc, request, tuple(size))[..., FETCHES].sum())


def run_versus(ctx: BenchContext) -> Versus:
    cfg, rc = ctx.config, ctx.raycaster
    size = cfg.versus_size
    fbo = rc.target(size)
    keys = list(dict.fromkeys(key for key, _ in VERSUS_SCENES))
    datasets = {k: ctx.dataset(k) for k in keys}
    frames: dict = {}
    for key, ds in datasets.items():
        if ds is None:
            continue
        for skipping in sorted({s for k, s in VERSUS_SCENES if k == key}):
            for c in VERSUS_CLASSIFICATIONS:
                job = FrameJob((key, skipping, c), ds.volume, ds.tf, ds.camera, versus_settings(c, skipping))
                frames[job.key] = frame_of(rc, fbo, job)
        for c in VERSUS_CLASSIFICATIONS:
            job = FrameJob((key, "every fetch", c), ds.volume, ds.tf, ds.camera, every_fetch(c))
            frames[job.key] = frame_of(rc, fbo, job)
        frames[(key, "ceiling")] = (lambda ds=ds: ceiling_frame(rc, fbo, ds.volume, ds.camera, every_fetch("post")))
    why_no_vtk = vtk_missing(ctx)
    with VTKProcess() as vtk:
        if why_no_vtk is None:
            try:
                for key, ds in datasets.items():
                    if ds is not None:
                        step = versus_settings("post", False).step(ds.volume.diagonal)
                        vtk.open(key, ds.volume, ds.tf, ds.camera, tuple(size), step)
                        frames[(key, "vtk")] = lambda key=key: vtk.frame(key)
            except VTKError as e:
                why_no_vtk = f"VTK could not render here: {e}"
                frames = {k: f for k, f in frames.items() if k[-1] != "vtk"}
        with ctx.progress(len(frames) * (cfg.warmup + cfg.table1_repeats), "versus") as bar:
            timings = time_rounds(frames, cfg.table1_repeats, cfg.warmup, bar.update)
        vtk_samples = {}
        if why_no_vtk is None:  # counted by a scene of its own, after the timed frames
            for key, ds in datasets.items():
                if ds is not None:
                    step = versus_settings("post", False).step(ds.volume.diagonal)
                    vtk_samples[key] = int(vtk.counts(ds.volume, ds.tf, ds.camera, tuple(size), step).sum())
    ms = {k: t.median_ms for k, t in timings.items()}
    fetches = {}
    for key, ds in datasets.items():
        if ds is not None:
            ceiling_frame(rc, fbo, ds.volume, ds.camera, every_fetch("post"))
            fetches[key] = fetch_count(fbo)
    rows = []
    for key, skipping in VERSUS_SCENES:
        ds = datasets[key]
        if ds is None:
            rows.append(SkippedDataset(dataset=key, reason=ctx.skip_reason(key) or "not available"))
            continue
        rows.append(VersusRow(dataset=key, title=ds.spec.title, skipping=skipping, vtk_ms=ms.get((key, "vtk")),
                              frame_ms={c: ms[(key, skipping, c)] for c in VERSUS_CLASSIFICATIONS},
                              all_fetches_ms={c: ms[(key, "every fetch", c)] for c in VERSUS_CLASSIFICATIONS},
                              ceiling_ms=ms[(key, "ceiling")], fetches=fetches[key],
                              vtk_samples=vtk_samples.get(key),
                              samples={c: counted_samples(rc, ds, versus_settings(c, skipping), size)
                                       for c in VERSUS_CLASSIFICATIONS}))
    out = Versus(size=list(size), samples=SAMPLES, termination=VERSUS_TERMINATION, repeats=cfg.table1_repeats,
                 settings=VERSUS_TEXT, vtk=why_no_vtk, rows=rows)
    if not any(isinstance(r, VersusRow) for r in rows):
        out.status, out.reason = Status.SKIPPED, "none of its datasets could be loaded"
    return out
