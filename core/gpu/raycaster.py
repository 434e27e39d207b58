"""The moderngl ray caster: binds what its parts hold and draws.

What to draw comes as one core.request.RenderRequest (:meth:`Raycaster.render_request`,
:meth:`Raycaster.draw_request`): its window, resolved settings and shading are read, never
derived again here. :meth:`Raycaster.render` takes the scene's parts and makes that request
(core.request.make_request).

Lighting (``shading``), tricubic reconstruction (``filter="cubic"``) and the iso-surface mode
(:meth:`Raycaster.render_isosurface`) are shader variants (core/gpu/variants.py) of the same
program; None / "linear" compile exactly the unlit trilinear shader.

Each part owns one kind of GL resource and its cache policy: VolumeTextures (one texture per
Volume.version), TransferTables (the classified TF: 1D table, integral functions,
pre-integration table and occupancy, by tf.key, unit, step and table size), ProgramLibrary
(compiled variants, the timed draw) and RenderTargets (framebuffers and the depth texture).
"""

from __future__ import annotations

import weakref
from collections import Counter

import numpy as np

from ..bricks import BRICK_VOXELS, MAX_LEVELS, attach, pyramid_of
from ..camera import Camera
from ..channels import BLENDS, MIN_SEGMENT_ALPHA, ChannelStyle, blend_weights
from ..cuts import CAPS, CUT_SHADING_VOXELS, MAX_CLIP_PLANES, MAX_CROPS, MAX_CUTAWAYS, CutBox, Cuts
from ..errors import SettingsError, VolRayError
from ..gradient import largest_change
from ..isosurface import ISO_BISECTIONS, ISO_STEP_VOXELS
from ..lighting import Shading
from ..occupancy import BRICK, occupancy
from ..request import RenderRequest, make_request
from ..scene import MAX_SCENE_FACES, SceneRequest
from ..settings import MAX_RAYS, RenderSettings
from ..shaders import NO_HIT, SHIPPED, Instrumentation, raycast_defines
from ..transfer import TransferFunction
from ..volume import Volume
from .bricks import BrickPool
from .context import create_context
from .coverage import Rect, intersect, screen_rect
from .gl import bind_texture, set_uniforms, write_uniform
from .lod import build_pyramid
from .memory import GpuMemory
from .programs import ProgramLibrary
from .tables import ADAPTIVE_PREINT, SPLIT_ERROR, Classification, TransferTables, adaptive_preint
from .target import DEPTH_TEXEL_BYTES, RenderTargets, target_bytes
from .variants import texture_form, variant_defines
from .volume_texture import LANE_CHANNELS, TEXTURE_DTYPES, GpuVolume, VolumeTextures


def subpixel_offsets(rays: int, jitter: bool) -> np.ndarray:
    """Fixed pixel offsets of the rays of one pixel: ray 0 at the centre, the others on the
    Halton (2, 3) sequence, so jittered images are deterministic."""
    out = np.zeros((MAX_RAYS, 2), dtype=np.float32)
    if jitter:
        for k in range(1, rays):
            out[k] = (_radical_inverse(k, 2) - 0.5, _radical_inverse(k, 3) - 0.5)
    return out


def _radical_inverse(i: int, base: int) -> float:
    result, f = 0.0, 1.0 / base
    while i:
        result += f * (i % base)
        i //= base
        f /= base
    return result


class Raycaster:
    """Renders volumes with a transfer function from a camera. One per GL context.

    ctx: a moderngl context to draw in (the caller keeps and releases it), or None: the ray
    caster makes its own and releases it in release(), or when it is garbage-collected.
    gpu_memory_budget: bytes of GPU memory it may use (default: core.gpu.memory's budget).
    downsample: a volume beyond the budget renders at a coarser level of detail (with a
    VolRayWarning) rather than raising GpuError. table_bits: 32 (float) or 8 (RGBA8
    pre-integration tables, for the bench's study). bricked: a one-channel volume beyond the
    budget renders trilinear frames through a brick pool (core/gpu/bricks.py) at the detail
    the view needs instead of downsampled whole; a volume with a pyramid (core.bricks.attach: an
    OME-Zarr store) always does. full_resolution: bricked frames ask for level 0 everywhere.

    GL calls go to the thread's current context, which a newly made context becomes: every
    public call makes the ray caster's own current first (:meth:`make_current`), so several
    ray casters can share a thread.
    """

    def __init__(self, ctx=None, *, gpu_memory_budget: int | None = None, downsample: bool = True,
                 table_bits: int = 32, bricked: bool = False, full_resolution: bool = False) -> None:
        self.ctx = ctx if ctx is not None else create_context()
        self.released = False
        # an own context is released when the ray caster is collected: releasing it frees every
        # GL object made in it, from whatever thread collects it (releasing objects one by one
        # there would reach whatever context is current on that thread). The callback holds
        # the context, not self, so nothing keeps the ray caster alive.
        self._finalizer = weakref.finalize(self, self.ctx.release) if ctx is None else None
        self.stats: Counter = Counter()  # uploads, table builds, compiles: for tests and benches
        self.last_frame_ms: float | None = None
        self.memory = GpuMemory(self.ctx, gpu_memory_budget)
        self.programs = ProgramLibrary(self.ctx, self.stats)
        self.volumes = VolumeTextures(self.ctx, self.stats, self.memory, downsample)
        self.tables = TransferTables(self.ctx, self.programs, self.stats, self.memory, table_bits)
        self.targets = RenderTargets(self.ctx, self.memory)
        self.bricks = BrickPool(self.ctx, self.stats, self.memory)
        self.bricked = bricked
        self.full_resolution = full_resolution
        self.last_bricks = None  # the latest bricked frame's core.gpu.bricks.BrickFrame
        self.renderer_name = self.programs.renderer_name
        self.software = self.programs.software
        self.timing_method = self.programs.timing_method

    @property
    def last_table_ms(self) -> float | None:
        """GPU time of the last pre-integration table build."""
        return self.tables.last_table_ms

    # -- rendering --------------------------------------------------------------------------
    def render_request(self, request: RenderRequest | SceneRequest, size: tuple[int, int] = (512, 512),
                       depth: np.ndarray | None = None) -> np.ndarray:
        """Premultiplied RGBA over transparent black, float32 (H, W, 4), row 0 at the top.

        depth: optional (H, W) window-space depth in [0, 1] of opaque geometry (row 0 at the
        top, as OpenGL's depth buffer read top-down); rays stop there. A request whose
        compositing shows a surface (iso) renders the iso-surface settings.iso in the colour
        its transfer function gives it (render_isosurface's image). A core.scene.SceneRequest
        renders its volumes in one integral (addon/shaders/scene.glsl).
        """
        fbo = self.target(size)
        self.draw_request(fbo, request, depth)
        if isinstance(request, SceneRequest):
            return _finite(_read(fbo), request.parts[0].volume,
                           f"a frame of {len(request.parts)} volumes, settings {request.settings.to_dict()}")
        return _finite(_read(fbo), request.volume,
                       f"transfer function {request.tf.name!r}, settings {request.settings.to_dict()}")

    def draw_request(self, fbo, request: RenderRequest | SceneRequest, depth: np.ndarray | None = None,
                     instrumentation: Instrumentation | None = None) -> float:
        """Ray-casts ``request`` into every pixel of ``fbo`` (within its scissor, where the caller
        set one): the rectangle where the kept part of the volume projects is shaded, the rest
        cleared to what a ray that keeps nothing writes (nothing is blended); returns the GPU time of the frame in milliseconds (see ``timing_method``). instrumentation:
        the bench's build of the ray caster (core/bench/instrumentation.py), else the shipped one."""
        self.make_current()
        if isinstance(request, SceneRequest):
            return self._draw_scene(fbo, request, depth, instrumentation)
        if request.tf is None:
            raise SettingsError("a request without a transfer function draws only in render_isosurface")
        if request.mode.surface:
            return self._draw_iso(fbo, request, iso_colour(request.tf, request.settings.iso), depth)
        return self._draw_raycast(fbo, request, depth, instrumentation)

    def render(self, volume: Volume, tf: TransferFunction, camera: Camera,
               size: tuple[int, int] = (512, 512), settings: RenderSettings | None = None,
               depth: np.ndarray | None = None, window: tuple[float, float] | None = None, *,
               shading: Shading | None = None, filter: str | None = None, cuts: Cuts | None = None,
               channels=None) -> np.ndarray:
        """:meth:`render_request` of the request core.request.make_request makes of these:
        window, a value window other than the volume's own (for objects that share one
        volume's texture); shading, the lighting (None: the settings' shading lit by a
        headlight; SettingsError with mip, which stays unlit); filter, None: settings.filter;
        cuts, what of the volume to keep (None: all); channels, the styles of a multi-channel
        volume's channels (core.channels.ChannelStyle; None: each with tf)."""
        return self.render_request(make_request(volume, tf, camera, settings, window=window, shading=shading,
                                                filter=filter, cuts=cuts, channels=channels), size, depth)

    def render_isosurface(self, request: RenderRequest, size: tuple[int, int],
                          color: tuple[float, float, float] = (1.0, 1.0, 1.0),
                          depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(premultiplied RGBA (H, W, 4), distance (H, W)) of the surface s = ``request.settings.iso``
        (windowed s), as core.reference.render_isosurface: ``color`` lit by the request's shading,
        opacity 1 (settings.rays rays a pixel average their colours: the edge's coverage); the
        request's transfer function, where it has one, is not read (draw_request colours a
        compositing="iso" request by it). distance: ray 0's distance of the hit from the camera's
        near plane in box units, +inf where it misses (Blender's compositing needs it). From the
        settings only iso, rays, jitter, filter and the shading apply; depth as in render_request."""
        self.make_current()
        fbo = self.targets.get(size, with_depth=True)
        self._draw_iso(fbo, request, color, depth)
        image = _finite(_read(fbo), request.volume, f"iso value {request.settings.iso:g}")
        distance = _read(fbo, attachment=1)[..., 0].astype(np.float64)
        distance[distance >= NO_HIT] = np.inf
        return image, distance

    def render_split_error(self, request: RenderRequest, size: tuple[int, int],
                           depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(the image of render_request, the per-pixel error indicator (H, W) float32) of a request
        that splits sharp segments (core.gpu.tables.adaptive_preint, one channel): on each split
        segment |split - unsplit| (adaptive.glsl's SPLIT_ERROR), accumulated along the ray."""
        if request.channels or not adaptive_preint(request.settings):
            raise SettingsError("the error estimate needs adaptive pre-integration: adaptive_preint on, "
                                "classification preint, compositing ftb or btf, one channel")
        self.make_current()
        fbo = self.targets.get(size, with_depth=True)
        self._draw_raycast(fbo, request, depth, split_error=True)
        image = _finite(_read(fbo), request.volume, f"transfer function {request.tf.name!r}")
        indicator = _read(fbo, attachment=1)[..., 0]
        return image, np.where(indicator >= NO_HIT, 0.0, indicator).astype(np.float32)  # NO_HIT: no ray set up

    def draw_program(self, fbo, name: str, volume: Volume, camera: Camera, settings: RenderSettings,
                     instrumentation: Instrumentation) -> float:
        """Draws program ``name`` of ``instrumentation`` (e.g. the bench's ceiling) into ``fbo``
        with the ray caster's ray uniforms and volume texture, no TF; returns its time in ms."""
        self.make_current()
        program = self.programs.get(name, instrumentation.defines, instrumentation.folders)
        bind_texture(self.volumes.get(volume).texture, "u_volume")
        set_uniforms(program, {"u_use_depth": False})
        self._set_ray_uniforms(program, fbo.size, volume, camera, settings)
        return self._draw(program, fbo, f"drawing {name} at {fbo.size[0]} x {fbo.size[1]}")

    def build_tables(self, tf: TransferFunction, unit: float, step: float, settings: RenderSettings) -> float:
        """Makes the tables ``settings.classification`` reads for (tf, unit, step) and waits for
        the GPU; returns the wall time in ms (the GPU time of a pre-integration build is then
        ``last_table_ms``)."""
        self.make_current()
        return self.tables.build(Classification(tf, unit, step, settings))

    def target(self, size: tuple[int, int]):
        """The ray caster's own RGBA32F framebuffer of ``size`` (W, H), cached."""
        self.make_current()
        return self.targets.get(size)

    def preint_table(self, tf: TransferFunction, unit: float, step: float,
                     settings: RenderSettings) -> np.ndarray:
        """The pre-integration table as (n, n, 4) float32, [s_b, s_f] (for tests)."""
        self.make_current()
        tex = self.tables.preint(Classification(tf, unit, step, settings))
        n = settings.preint_table_size
        table = np.frombuffer(tex.read(), dtype=np.uint8 if self.tables.table_bits == 8 else np.float32)
        return (table / 255.0 if self.tables.table_bits == 8 else table).astype(np.float32).reshape(n, n, 4)

    # -- binding ----------------------------------------------------------------------------
    def _draw_iso(self, fbo, request: RenderRequest, color, depth) -> float:
        """Draws the iso-surface s = settings.iso of ``request`` in ``color`` into ``fbo`` (its
        second attachment, where it has one, gets ray 0's hit distance); returns the frame's GPU
        time in ms. The settings hold the iso value inside (0, 1) (core.settings.ISO_MARGIN)."""
        colour = _colour(color)
        settings, volume = request.settings, request.volume
        iso = settings.iso
        width, height = fbo.size
        cuts = request.cuts.within(volume.extent)
        reserve = target_bytes(width, height, True) + (0 if depth is None else width * height * DEPTH_TEXEL_BYTES)
        pyramid = self._pyramid(request, reserve)
        program = self.programs.get("raycast", variant_defines(raycast_defines(settings), request.shading,
                                                               settings.filter, iso=True, cuts=cuts)
                                    + brick_defines(pyramid))
        uploaded = self._bind_volume(program, request, reserve, pyramid, fbo.size)
        if depth is not None:
            self.targets.bind_depth(depth, width, height)
        voxel = float(np.min(volume.extent / np.array(uploaded.dims)))
        step = ISO_STEP_VOXELS * voxel
        set_uniforms(program, {"u_use_depth": depth is not None, "u_iso": float(iso), "u_iso_step": step,
                               "u_iso_max_steps": int(np.ceil(volume.diagonal / step)) + 2,
                               "u_iso_bisections": ISO_BISECTIONS, "u_iso_color": colour})
        set_cut_uniforms(program, cuts, settings.cut_shading, voxel)
        self._set_ray_uniforms(program, fbo.size, volume, request.camera, settings)
        self.last_frame_ms = self._draw(program, fbo, f"iso-surface {width} x {height}",
                                        screen_rect(request.camera, volume.extent, cuts, fbo.size))
        self.stats["frames"] += 1
        return self.last_frame_ms

    def _draw_raycast(self, fbo, request: RenderRequest, depth,
                      instrumentation: Instrumentation | None = None, split_error: bool = False) -> float:
        settings, volume = request.settings, request.volume
        cuts = request.cuts.within(volume.extent)
        defines = variant_defines(raycast_defines(settings), request.shading, settings.filter, cuts=cuts,
                                  channels=volume.channel_count)
        if request.channels:
            defines = (*defines, *channel_defines(request.channels))
        elif adaptive_preint(settings):
            defines = (*defines, ADAPTIVE_PREINT, *((SPLIT_ERROR,) if split_error else ()))
        folders = SHIPPED
        if instrumentation is not None:
            defines, folders = (*defines, *instrumentation.defines), instrumentation.folders
        width, height = fbo.size
        classifications = tuple(Classification(style.tf, style.tf.resolve_unit(volume.default_unit), request.step,
                                               settings) for style in request.channels)
        classification = classifications[0] if classifications else Classification(
            request.tf, request.unit, request.step, settings)
        reserve = sum(c.table_bytes(self.tables.table_bits) for c in classifications or (classification,)) + (
            target_bytes(width, height) + (0 if depth is None else width * height * DEPTH_TEXEL_BYTES))
        pyramid = self._pyramid(request, reserve)
        program = self.programs.get("raycast", (*defines, *brick_defines(pyramid)), folders)
        self.tables.bind(classification)  # first: a table beyond the budget is named as such
        if ADAPTIVE_PREINT in defines:
            self.tables.bind_adaptive(program, classification)
        if classifications:
            tfs, tables = self.tables.channel_tables(classifications)
            bind_texture(tfs, "u_channel_tfs")
            if tables is not None:
                bind_texture(tables, "u_channel_tables")
        uploaded = self._bind_volume(program, request, reserve, pyramid, fbo.size, classification)
        if depth is not None:
            self.targets.bind_depth(depth, width, height)
        # the mip channels' peaks need every sample of every ray: no skipping, coherence or early end
        projections = bool(request.channels) and bool(blend_weights(request.channels, "mip").any())
        # the brick ranges bound trilinear values only: the B-spline reaches two voxels out and
        # its coefficients overshoot the data, so tricubic frames march every brick
        skip = (settings.empty_skipping and request.mode.skips_empty and not uploaded.cubic and not projections
                and uploaded.brick_ranges[0].shape[:3] == tuple(int(n) for n in uploaded.brick_count[::-1]))
        if skip and classifications:
            bind_texture(self.tables.channel_occupancy(
                classifications, tuple(style.shown for style in request.channels), id(volume), uploaded,
                tuple(volume.to_stored(style.window) for style in request.channels)), "u_occupancy")
        elif skip:
            bind_texture(self.tables.occupancy(classification, id(volume), uploaded, request.stored_window),
                         "u_occupancy")
        if classifications:
            set_channel_uniforms(program, request, uploaded, classifications)
        set_uniforms(program, {
            "u_use_depth": depth is not None, "u_unit": classification.unit,
            "u_termination": NO_TERMINATION if projections else float(settings.termination),
            "u_tf_size": float(settings.table_size),
            "u_table_size": float(settings.preint_table_size), "u_coherence": settings.coherence and not projections,
            "u_skip_empty": skip,
            # (lit bricked frames: the atlas's size is not the voxels' that bound lit long segments)
            "u_adaptive": (skip and settings.adaptive_steps and settings.classification_mode.adaptive
                           and not (pyramid is not None and request.shading is not None)
                           and not classifications),
            "u_brick_scale": uploaded.brick_scale(volume.extent),
            "u_brick_count": uploaded.brick_count,
        })
        set_cut_uniforms(program, cuts, settings.cut_shading,
                         float(np.min(volume.extent / np.array(uploaded.dims))))
        self._set_ray_uniforms(program, fbo.size, volume, request.camera, settings)
        self.last_frame_ms = self._draw(program, fbo, f"ray casting {width} x {height} ({settings.classification}, "
                                                      f"{settings.compositing})",
                                        screen_rect(request.camera, volume.extent, cuts, fbo.size))
        self.stats["frames"] += 1
        return self.last_frame_ms

    def _pyramid(self, request: RenderRequest, reserve: int):
        """The pyramid a frame of ``request`` renders through, or None (one texture): trilinear
        frames of one channel (lit or not), of a volume with a pyramid or, where ``bricked``, one
        whose single texture would be coarser than level 0."""
        volume = request.volume
        if texture_form(request.shading, request.settings.filter) == "cubic" or volume.channel_count != 1:
            return None
        pyramid = pyramid_of(volume)
        form = texture_form(request.shading, request.settings.filter)
        if pyramid is None and self.bricked and (self.full_resolution or
                                                 self.volumes.choose_level(volume, reserve, form) > 0):
            pyramid = build_pyramid(volume.data, volume.name, progress=True)
            attach(volume, pyramid)
        return pyramid

    def _draw_scene(self, fbo, request: SceneRequest, depth, instrumentation: Instrumentation | None = None) -> float:
        """Draws a frame of several volumes (core/scene.py): their channels, in volume order, are
        the channels' sample, each volume's texels scattered into its channels' slots; no
        empty-space skipping (each volume has its own bricks)."""
        settings, parts = request.settings, request.parts
        styles = [(part, style) for part in parts for style in part.channels]
        lanes = _lanes(len(styles))
        defines = (*variant_defines(raycast_defines(settings), request.shading, "linear", channels=len(styles)),
                   *channel_defines(tuple(style for _, style in styles)),
                   f"SCENE {len(parts)}", f"SCENE_FACES {MAX_SCENE_FACES}")
        folders = SHIPPED
        if instrumentation is not None:
            defines, folders = (*defines, *instrumentation.defines), instrumentation.folders
        width, height = fbo.size
        program = self.programs.get("raycast", defines, folders)
        # each channel's table for its volume's own step (a piece marched finer scales it)
        steps = [step for part, step in zip(parts, request.steps, strict=True) for _ in part.channels]
        classifications = tuple(Classification(style.tf, style.tf.resolve_unit(part.volume.default_unit),
                                               step, settings) for (part, style), step in zip(styles, steps, strict=True))
        reserve = sum(c.table_bytes(self.tables.table_bits) for c in classifications) + (
            target_bytes(width, height) + (0 if depth is None else width * height * DEPTH_TEXEL_BYTES))
        self.tables.bind(classifications[0])  # first: a table beyond the budget is named as such
        tfs, tables = self.tables.channel_tables(classifications)
        bind_texture(tfs, "u_channel_tfs")
        if tables is not None:
            bind_texture(tables, "u_channel_tables")
        slots = lanes * LANE_CHANNELS
        lo, scale = np.zeros(slots), np.zeros(slots)
        weights = {blend: np.zeros(slots) for blend in BLENDS}
        scatter = np.zeros((len(parts), lanes, 4, 4))  # volume, lane, slot in the lane, texel component
        first, change = 0, 0.0
        for index, part in enumerate(parts):
            uploaded = self.volumes.get(part.volume, reserve, "scalar")
            bind_texture(uploaded.texture, SCENE_VOLUMES[index])
            change = max(change, channels_change(uploaded, part))
            for component, style in enumerate(part.channels):
                slot = first + component
                scatter[index, slot // LANE_CHANNELS, slot % LANE_CHANNELS, component] = 1.0
                vlo, vhi = part.volume.to_stored(style.window)
                lo[slot] = (vlo - uploaded.value_offset) / uploaded.value_scale
                scale[slot] = uploaded.value_scale / (vhi - vlo)
                for blend in BLENDS:
                    weights[blend][slot] = style.weight if style.shown and style.blend == blend else 0.0
            first += len(part.channels)
        # mat4 uniforms are column-major: each matrix written transposed
        write_uniform(program, "u_scene_scatter", np.swapaxes(scatter, -1, -2))
        write_uniform(program, "u_scene_slots", scatter.max(axis=-1))
        if depth is not None:
            self.targets.bind_depth(depth, width, height)
        write_uniform(program, "u_channel_lo", lo)
        write_uniform(program, "u_channel_scale", scale)
        for blend in BLENDS:
            write_uniform(program, f"u_{blend}", weights[blend])
        write_uniform(program, "u_channel_unit", np.array([c.unit for c in classifications]))
        write_uniform(program, "u_scene_texture", np.stack([m.T for m in request.to_texture]))
        write_uniform(program, "u_scene_extent", np.stack([part.volume.extent for part in parts]))
        write_uniform(program, "u_scene_step", np.array(request.steps))
        write_uniform(program, "u_channel_step", np.array(steps))
        faces = np.zeros((len(parts), MAX_SCENE_FACES, 4))
        for index, own in enumerate(request.faces):
            faces[index, :len(own)] = own
        write_uniform(program, "u_scene_faces", faces)
        write_uniform(program, "u_scene_face_count", np.array([len(own) for own in request.faces]), dtype="i4")
        if request.shading is not None:
            # the fade's unit is each volume's voxel, folded into its gradients (u_scene_voxel)
            write_uniform(program, "u_scene_voxel", np.array(request.voxels))
            set_uniforms(program, request.shading.uniforms(1.0, largest_change=change))
        set_uniforms(program, {
            "u_use_depth": depth is not None, "u_unit": classifications[0].unit,
            "u_termination": float(settings.termination), "u_tf_size": float(settings.table_size),
            "u_table_size": float(settings.preint_table_size), "u_coherence": settings.coherence,
            "u_skip_empty": False, "u_adaptive": False, "u_channel_projections": False,
            "u_brick_scale": (1.0, 1.0, 1.0), "u_brick_count": (1.0, 1.0, 1.0),
        })
        self._set_rays(program, fbo.size, request.extent, request.step, request.camera, settings)
        self.last_frame_ms = self._draw(program, fbo, f"ray casting {len(parts)} volumes {width} x {height} "
                                                      f"({settings.classification}, {settings.compositing})",
                                        screen_rect(request.camera, request.extent, Cuts(), fbo.size))
        self.stats["frames"] += 1
        return self.last_frame_ms

    def _bind_volume(self, program, request: RenderRequest, reserve: int, pyramid=None, size=(1, 1),
                     classification: Classification | None = None) -> GpuVolume:
        """Uploads (where needed) and binds the request's volume texture for its filter (or,
        with ``pyramid``, the brick pool and page table for this view); sets the value window in
        force and, for a lit variant, the Lighting uniform."""
        volume, shading = request.volume, request.shading
        if pyramid is not None:
            uploaded = self._bind_bricks(program, request, reserve, pyramid, size, classification)
        else:
            uploaded = self.volumes.get(volume, reserve, texture_form(shading, request.settings.filter,
                                                                      volume.channel_count))
        bind_texture(uploaded.texture, "u_volume")
        if uploaded.upper is not None:
            bind_texture(uploaded.upper, "u_volume_upper")
        scale, offset = uploaded.value_scale, uploaded.value_offset
        vlo, vhi = request.stored_window
        set_uniforms(program, {"u_window": ((vlo - offset) / scale, scale / (vhi - vlo))})
        if uploaded.form == "lit":
            set_uniforms(program, uploaded.gradient_uniforms(volume.extent))
        if shading is not None:
            # the fade's unit: the finest voxel of what the GPU holds (a coarser level of detail
            # has coarser voxels)
            voxel = float(np.min(volume.extent / np.array(uploaded.dims)))
            if request.channels:
                change = channels_change(uploaded, request)
            else:
                span = 0.0 if uploaded.gradient_code is not None else float(np.ptp(np.concatenate(uploaded.brick_ranges)))
                change = largest_change(uploaded.gradient_code, span, vhi - vlo)
            set_uniforms(program, shading.uniforms(voxel, largest_change=change))
        return uploaded

    def _bind_bricks(self, program, request: RenderRequest, reserve: int, pyramid, size,
                     classification: Classification | None) -> GpuVolume:
        """The brick pool holding this view's bricks of ``pyramid`` (core/gpu/bricks.py), its page
        table bound, as a GpuVolume of level-0 dims."""
        volume, settings = request.volume, request.settings
        self.bricks.prepare(pyramid, reserve)
        visible = None
        if classification is not None and settings.empty_skipping and request.mode.skips_empty:
            extinction = self.tables.tf_table(classification)[1][:, 3]
            window = request.stored_window

            def visible(lo, hi):
                return occupancy(lo[None, None], hi[None, None], window, extinction)[0, 0] > 0

        frame = self.bricks.update(request.camera, size, volume.extent, settings.step(volume.diagonal), visible,
                                   self.full_resolution, strict=not self.volumes.allow_downsample)
        bind_texture(self.bricks.page_table, "u_page_table")
        set_uniforms(program, self.bricks.uniforms(volume.extent))
        for name, value in self.bricks.level_arrays().items():
            write_uniform(program, name, value)
        self.last_bricks = frame
        scale = TEXTURE_DTYPES[pyramid.dtype][1]
        # empty-space skipping reads level 0's ranges where all are known (a pyramid built here:
        # per 8^3 as the single texture's); a store read lazily (OME-Zarr) skips only the empty
        # bricks the plan leaves out (the overview's range stands in for the lighting's largest
        # change there)
        brick, (lo, hi) = BRICK_VOXELS, pyramid.ranges[0]
        if pyramid.fine_ranges is not None:
            brick, (lo, hi) = BRICK, pyramid.fine_ranges
        elif np.isnan(lo).any():
            lo, hi = np.full((1, 1, 1), float(np.min(volume.data))), np.full((1, 1, 1), float(np.max(volume.data)))
        return GpuVolume(self.bricks.atlas, scale, pyramid.dims, volume.version, 0, volume.data,
                         warning=frame.warning, brick=brick, _ranges=(lo, hi))

    def _set_ray_uniforms(self, program, size, volume: Volume, camera: Camera, settings: RenderSettings) -> None:
        """The uniforms of ray.glsl: the rays of every pixel and their step."""
        self._set_rays(program, size, volume.extent, settings.step(volume.diagonal), camera, settings)

    def _set_rays(self, program, size, extent: np.ndarray, step: float, camera: Camera,
                  settings: RenderSettings) -> None:
        """The uniforms of ray.glsl for a box [0, extent] and rays of ``step``."""
        width, height = size
        diagonal = float(np.linalg.norm(extent))
        set_uniforms(program, {"u_extent": tuple(extent), "u_viewport": (float(width), float(height)),
                               "u_step": step, "u_rays": settings.rays, "u_jitter": settings.jitter,
                               "u_max_segments": int(np.ceil(diagonal / step)) + 2})
        for name, value in camera.ray_coefficients(width, height).items():
            write_uniform(program, "u_" + name, value)
        write_uniform(program, "u_subpixel", subpixel_offsets(settings.rays, settings.jitter))

    def _draw(self, program, fbo, what: str, rect: Rect | None = None) -> float:
        """Draws ``program`` into ``fbo``, only into ``rect`` where given (the pixels whose rays
        can keep anything: core/gpu/coverage.py); the caller's scissor (a band of the frame)
        bounds both the draw and the clear of the pixels outside ``rect``."""
        import moderngl

        fbo.use()
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST)
        if rect is None:
            return self.programs.draw(program, what)
        region = fbo.scissor  # the caller's, else the whole target
        drawn = intersect(region, rect)
        if drawn != region:
            _clear_misses(fbo)
        fbo.scissor = drawn
        try:
            fbo.use()
            return self.programs.draw(program, what)
        finally:
            fbo.scissor = region

    # -- lifetime ---------------------------------------------------------------------------
    def make_current(self) -> None:
        """Makes this ray caster's context the thread's current one (moderngl's ``__enter__``
        does that; its ``__exit__`` would leave no context current, so it is not called)."""
        if not self.released:
            self.ctx.__enter__()

    def release(self) -> None:
        """Releases every GL object, and the context where the ray caster made it."""
        if self.released:
            return
        self.make_current()  # the objects are released in the context that made them
        for part in (self.volumes, self.bricks, self.tables, self.targets, self.programs):
            part.release()
        if self._finalizer is not None:
            self._finalizer()
        self.released = True

    def __enter__(self) -> Raycaster:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


# u_termination that no opacity reaches: the ray marches to its end
NO_TERMINATION = 2.0
# the sampler of each volume of a frame of several (core/scene.py)
SCENE_VOLUMES = ("u_volume", "u_scene_volume1", "u_scene_volume2", "u_scene_volume3")


def brick_defines(pyramid) -> tuple[str, ...]:
    """The #defines of addon/shaders/bricks.glsl (none for a single texture)."""
    if pyramid is None:
        return ()
    return ("BRICKED", f"BRICK_VOXELS {BRICK_VOXELS:.1f}", f"BRICK_LEVELS {MAX_LEVELS}")


def channel_defines(styles: tuple[ChannelStyle, ...]) -> tuple[str, ...]:
    """The #defines of addon/shaders/channels.glsl for a volume of channels styled ``styles``:
    its emitting (shown media or additive) channels are compiled in, one bit a channel, so that
    a hidden channel costs a frame nothing per sample (one program per set of them)."""
    count = len(styles)
    emitting = blend_weights(styles, "media") + blend_weights(styles, "additive") > 0.0
    mask = sum(1 << index for index in np.flatnonzero(emitting))
    return (f"CHANNELS {count}", f"CHANNEL_LANES {_lanes(count)}", f"CHANNEL_MIN_ALPHA {MIN_SEGMENT_ALPHA:.1e}",
            f"EMITTING_CHANNELS {mask}")


def _lanes(count: int) -> int:
    """The volume textures (of up to LANE_CHANNELS components) of ``count`` channels."""
    return -(-count // LANE_CHANNELS)


def channels_change(uploaded: GpuVolume, request: RenderRequest) -> float:
    """A bound of |grad s| h (core.gradient.largest_change) over the channels of ``request``'s
    volume, each in its own window: the largest of theirs."""
    lo, hi = uploaded.brick_ranges
    lo, hi = lo.reshape(*lo.shape[:3], -1), hi.reshape(*hi.shape[:3], -1)
    return max(largest_change(None, float(hi[..., c].max() - lo[..., c].min()), wide - narrow)
               for c, (narrow, wide) in enumerate(request.volume.to_stored(style.window)
                                                  for style in request.channels))


def set_channel_uniforms(program, request: RenderRequest, uploaded: GpuVolume,
                         classifications: tuple[Classification, ...]) -> None:
    """The uniforms of addon/shaders/channels.glsl: each channel's window in texel units, its
    blend weights and opacity unit (unused components 0)."""
    slots = _lanes(len(request.channels)) * LANE_CHANNELS  # unused components stay 0
    lo, scale = np.zeros(slots), np.zeros(slots)
    for index, style in enumerate(request.channels):
        vlo, vhi = request.volume.to_stored(style.window)
        lo[index] = (vlo - uploaded.value_offset) / uploaded.value_scale
        scale[index] = uploaded.value_scale / (vhi - vlo)
    write_uniform(program, "u_channel_lo", lo)
    write_uniform(program, "u_channel_scale", scale)
    for blend in BLENDS:
        weights = blend_weights(request.channels, blend)
        write_uniform(program, f"u_{blend}", np.pad(weights, (0, slots - len(weights))))
    set_uniforms(program, {"u_channel_projections": bool(blend_weights(request.channels, "mip").any())})
    write_uniform(program, "u_channel_unit", np.array([c.unit for c in classifications]))


def set_cut_uniforms(program, cuts: Cuts, cut_shading: bool, voxel: float) -> None:
    """The uniforms of addon/shaders/cuts.glsl for ``cuts`` (nothing for Cuts(): an uncut
    program has none); voxel: the finest voxel of the uploaded volume, box units (how deep a
    cut face's lighting reaches)."""
    if not cuts:
        return
    planes = np.zeros((MAX_CLIP_PLANES, 4))
    plane_caps = np.zeros(MAX_CLIP_PLANES, dtype=np.int32)
    for i, plane in enumerate(cuts.planes):
        planes[i] = (*plane.normal, plane.offset)
        plane_caps[i] = CAPS.index(plane.cap)
    write_uniform(program, "u_clip_planes", planes)
    write_uniform(program, "u_clip_caps", plane_caps, dtype="i4")
    for kind, boxes, most in (("crop", cuts.crops, MAX_CROPS), ("cutaway", cuts.cutaways, MAX_CUTAWAYS)):
        slabs, caps = _box_slabs(boxes, most)
        write_uniform(program, f"u_{kind}_slabs", slabs)
        write_uniform(program, f"u_{kind}_caps", caps, dtype="i4")
    set_uniforms(program, {"u_clip_count": len(cuts.planes), "u_crop_count": len(cuts.crops),
                           "u_cutaway_count": len(cuts.cutaways), "u_cut_shading": bool(cut_shading),
                           "u_cut_depth": CUT_SHADING_VOXELS * voxel})


def _box_slabs(boxes: tuple[CutBox, ...], most: int) -> tuple[np.ndarray, np.ndarray]:
    """(3 * most, 4) slabs (normal, centre: CutBox.slabs) and (most,) cap indices of boxes."""
    slabs = np.zeros((3 * most, 4))
    caps = np.zeros(most, dtype=np.int32)
    for j, box in enumerate(boxes):
        normals, centres = box.slabs
        slabs[3 * j:3 * j + 3] = np.column_stack([normals, centres])
        caps[j] = CAPS.index(box.cap)
    return slabs, caps


def _clear_misses(fbo) -> None:
    """Clears ``fbo`` (within its scissor) to what raycast.glsl writes for a pixel whose rays
    keep nothing: transparent black, and NO_HIT as the distance of a second attachment."""
    fbo.clear(0.0, 0.0, 0.0, 0.0)
    if len(fbo.color_attachments) > 1:
        mask = fbo.color_mask
        fbo.color_mask = ((False,) * 4, (True, False, False, False))
        fbo.clear(NO_HIT, 0.0, 0.0, 0.0)
        fbo.color_mask = mask


def iso_colour(tf: TransferFunction, iso: float) -> tuple[float, float, float]:
    """The colour ``tf`` gives the windowed value ``iso``: the iso-surface's colour."""
    return tuple(float(c) for c in tf.rgba(np.array([iso]))[0, :3])  # type: ignore[return-value]


def _read(fbo, attachment: int = 0) -> np.ndarray:
    width, height = fbo.size
    components = 4 if attachment == 0 else 1
    pixels = np.frombuffer(fbo.read(components=components, attachment=attachment, dtype="f4"), dtype=np.float32)
    return pixels.reshape(height, width, components)[::-1].copy()


def _finite(image: np.ndarray, volume: Volume, what: str) -> np.ndarray:
    bad = int(np.count_nonzero(~np.isfinite(image).all(axis=-1)))
    if bad:
        raise VolRayError(f"rendering {volume.name} gave {bad} non-finite pixel(s) of {image.shape[1]} x "
                          f"{image.shape[0]} ({what}); colours or extinctions this large overflow float32")
    return image


def _colour(color) -> tuple[float, float, float]:
    try:
        rgb = tuple(float(c) for c in color)
    except (TypeError, ValueError):
        raise SettingsError(f"iso-surface color must be three numbers, got {color!r}") from None
    if len(rgb) != 3 or not all(np.isfinite(c) and c >= 0 for c in rgb):
        raise SettingsError(f"iso-surface color must be three non-negative numbers, got {color!r}")
    return rgb  # type: ignore[return-value]
