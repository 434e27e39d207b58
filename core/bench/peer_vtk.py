"""Section 6: a peer on the same machine. VTK's GPU ray caster (vtkOpenGLGPUVolumeRayCastMapper,
post-classification with opacity correction) on the same volume, camera, image size and
sample distance, with the equivalent transfer function, timed and compared with our reference.

VTK is a benchmark extra (requirements-bench.txt), never a runtime dependency: it is imported
here only, lazily, and the section records why it was skipped when it cannot run. Headless,
VTK >= 9.4 picks its EGL render window by itself when there is no X display (it tries X
first and logs a warning); VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow makes it go to EGL
directly, which is what runs on llvmpipe here.
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from .config import PAPER_SAMPLES
from .context import BenchContext
from .metrics import psnr, rmse
from .modes import exact_settings
from .references import RefJob
from .results import Peer, PeerRow, SkippedSection, Status
from .timing import FrameJob, time_interleaved

PEER_DATASETS = ("bucky", "engine", "orange", "daisy")  # the first present is used
SAMPLES = PAPER_SAMPLES  # rays=1: sample distance = diagonal / SAMPLES, the paper's budget per pixel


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

    def __init__(self, volume, tf, camera, size: tuple[int, int], sample_distance: float) -> None:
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

    def read(self) -> np.ndarray:
        """Premultiplied RGBA (the colour composited over black), row 0 at the top."""
        from vtkmodules.vtkCommonCore import vtkFloatArray

        width, height = self.size
        out = vtkFloatArray()
        self.window.GetRGBAPixelData(0, 0, width - 1, height - 1, 0, out)
        pixels = self._ns.vtk_to_numpy(out).reshape(height, width, 4)
        return pixels[::-1].astype(np.float64)

    def renderer_string(self) -> str:
        caps = self.window.ReportCapabilities() or ""
        for line in caps.splitlines():
            if "renderer" in line.lower():
                return line.split(":", 1)[-1].strip()
        return "unknown"

    def release(self) -> None:
        self.window.Finalize()


def _vtk_worker(volume, tf, camera, error_size, timing_size, step, warmup, repeats) -> dict:
    """Runs in a child process: VTK makes its own GL context current, which must not happen
    under our moderngl context (and a crash in VTK's GL setup must not end the bench)."""
    small = VTKScene(volume, tf, camera, error_size, step)
    small.frame_ms()
    image = small.read()
    small.release()
    big = VTKScene(volume, tf, camera, timing_size, step)
    times = [big.frame_ms() for _ in range(warmup + 1 + repeats)][warmup + 1:]  # its 1st frame compiles
    info = {"vtk_version": big.version, "vtk_window": big.window_class, "vtk_renderer": big.renderer_string()}
    big.release()
    return {"image": image, "times": times, **info}


def run(ctx: BenchContext) -> Peer | SkippedSection:
    cfg = ctx.config
    if not cfg.peer:
        return SkippedSection(reason="disabled for this run (--no-peer)")
    from importlib.util import find_spec

    if find_spec("vtkmodules") is None:  # VTK itself is imported in the child process only
        return SkippedSection(reason="VTK is not installed; pip install -r requirements-bench.txt")
    ds = next((d for k in PEER_DATASETS if (d := ctx.dataset(k)) is not None), None)
    if ds is None:
        return SkippedSection(reason="no dataset available")
    settings = {c: exact_settings(c, "exp", SAMPLES, termination=0.99) for c in ("post", "preint")}
    step = settings["post"].step(ds.volume.diagonal)
    reference = ctx.refs.get(RefJob(ds.volume, ds.tf, ds.camera, cfg.accuracy_size))
    out = Peer(dataset=ds.spec.key, title=ds.spec.title, samples=SAMPLES, sample_distance=step,
               error_size=list(cfg.accuracy_size), timing_size=list(cfg.timing_size), repeats=cfg.table1_repeats,
               rows=[])
    with ctx.progress(1, "VTK peer") as bar:
        try:
            with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
                vtk_out = pool.submit(_vtk_worker, ds.volume, ds.tf, ds.camera, tuple(cfg.accuracy_size),
                                      tuple(cfg.timing_size), step, cfg.warmup, cfg.table1_repeats).result()
        except Exception as e:  # a VTK without a working offscreen GL: say exactly what failed
            out.status, out.reason = Status.SKIPPED, f"VTK could not render here: {type(e).__name__}: {e}"
            return out
        bar.update()
    vtk_image = vtk_out["image"]
    out.vtk_version, out.vtk_window, out.vtk_renderer = (vtk_out["vtk_version"], vtk_out["vtk_window"],
                                                         vtk_out["vtk_renderer"])
    out.rows.append(_row("VTK GPU ray caster (post-classification)", vtk_image, reference,
                         statistics.median(vtk_out["times"])))
    jobs = [FrameJob(c, ds.volume, ds.tf, ds.camera, s) for c, s in settings.items()]
    timings = time_interleaved(ctx.raycaster, cfg.timing_size, jobs, cfg.table1_repeats, cfg.warmup)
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
