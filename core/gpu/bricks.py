"""Bricked volumes on the GPU: a brick pool (one atlas 3D texture of fixed size, SLOT_VOXELS^3
texels a slot) and a page table (an RGBA32F texture of level-0 cells: for the finest resident
brick covering the cell, the bias of its map from level-0 voxel edges to atlas coordinates, and
its level, whose scale is a uniform), which addon/shaders/bricks.glsl walks.

Per frame, core.bricks.plan_frame chooses the bricks; those not resident yet are read from the
host (core.bricks.Pyramid.brick) and written into free slots, the least recently used slots
given up first. The pool is as large as the GPU budget leaves beside the frame's other textures
(never larger than the whole pyramid, never past the 3D texture size); where it holds less than
the view asks for, the frame renders coarser bricks and warns (VolRayWarning), never blank.

A lazily built pyramid (core.gpu.lod.LazyLevel) builds a coarse brick from the finer levels the
first time a frame needs it. A pool with ``progressive`` seconds (a viewport) builds bricks, the
finest first, for at most that long a frame, each from voxels already there (Pyramid.is_cheap),
and shows the rest as previews (Pyramid.preview), replaced by the built bricks
in later frames (BrickFrame.previews says how many are left); a pool without (final frames, the
default) waits for every brick the frame needs."""

from __future__ import annotations

import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..bricks import BRICK_VOXELS, MAX_LEVELS, SLOT_VOXELS, FramePlan, Pyramid, page_table, plan_frame
from ..camera import Camera
from ..errors import GpuError, VolRayWarning
from ..limits import describe_bytes
from .gl import check_gl
from .memory import GpuMemory

MAX_SLOTS_PER_AXIS = 255  # the slot grid's side at most (the 3D texture size bounds it first)
PAGE_TEXEL_BYTES = 16  # RGBA32F


@dataclass
class BrickFrame:
    """What one frame of a bricked volume used: for tests, benches and front ends."""

    plan: FramePlan
    uploaded: int  # bricks written into the pool for this frame
    uploaded_bytes: int
    resident: int  # bricks in the pool after it
    slots: int
    warning: str | None
    pending: int = 0  # bricks of the plan left for a later frame (BrickPool.progressive)
    previews: int = 0  # bricks shown as previews, not built yet (BrickPool.progressive)

    @property
    def drawn(self) -> int:
        """Bricks of the plan the frame samples from (resident, built or previewed)."""
        return len(self.plan.bricks) - self.pending

    @property
    def exact(self) -> int:
        """Bricks of the plan drawn from their own voxels (resident and built, not previews)."""
        return self.drawn - self.previews

    @property
    def complete(self) -> bool:
        """Every brick of the plan resident and built: the frame a final render would give."""
        return self.pending == 0 and self.previews == 0

    @property
    def loaded_voxels(self) -> int:
        """Voxels (bricks' cores) the frame samples from."""
        return self.drawn * BRICK_VOXELS ** 3


class BrickPool:
    """The pool and page table of one pyramid at a time, in one ray caster's context."""

    def __init__(self, ctx, stats, memory: GpuMemory) -> None:
        self.ctx = ctx
        self.stats = stats
        self.memory = memory
        self.pyramid: Pyramid | None = None
        self.atlas = None
        self.page_table = None
        self.grid = (0, 0, 0)  # slots per axis
        self.resident: OrderedDict[tuple, int] = OrderedDict()  # (level, brick) -> slot
        self.free: list[int] = []
        self._page_key: bytes | None = None
        self.last_frame: BrickFrame | None = None
        # seconds a frame may spend on bricks (None: every brick of the plan, built): a viewport
        # draws at once with what is resident and refines over its next draws
        self.progressive: float | None = None
        self.previews: set[tuple] = set()  # resident keys whose slot holds a preview

    @property
    def slots(self) -> int:
        return int(np.prod(self.grid))

    def prepare(self, pyramid: Pyramid, reserve: int) -> None:
        """A pool for ``pyramid`` (kept while the pyramid and the budget stay the same)."""
        budget, _ = self.memory.budget()
        cells = pyramid.cells
        page_bytes = int(np.prod(cells)) * PAGE_TEXEL_BYTES
        room = budget - reserve - page_bytes
        side_limit = self.ctx.info.get("GL_MAX_3D_TEXTURE_SIZE", 2048)
        per_axis = min(side_limit // SLOT_VOXELS, MAX_SLOTS_PER_AXIS)
        total = sum(int(np.prod(level.bricks)) for level in pyramid.levels)
        grid = _slot_grid(total, min(max(room, 0) // pyramid.slot_bytes, per_axis ** 3), per_axis)
        if self.pyramid is pyramid and grid == self.grid:
            return
        self.release()
        if not any(grid):
            raise GpuError(f"{pyramid.name}: not one brick ({describe_bytes(pyramid.slot_bytes)}) fits "
                           f"{self.memory.describe()} beside {describe_bytes(reserve + page_bytes)} of tables, "
                           "page table and render target")
        import moderngl

        gl_dtype = {1: "f1", 2: "nu2", 4: "f4"}[pyramid.dtype.itemsize]
        what = f"allocating the brick pool of {pyramid.name} ({grid[0] * grid[1] * grid[2]} bricks)"
        try:
            self.atlas = self.ctx.texture3d(tuple(n * SLOT_VOXELS for n in grid), 1, dtype=gl_dtype)
            self.page_table = self.ctx.texture3d(cells, 4, dtype="f4")
            check_gl(self.ctx, what)
        except moderngl.Error as e:
            self.release()
            raise GpuError(f"{what}: {e}") from None
        self.atlas.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.atlas.repeat_x = self.atlas.repeat_y = self.atlas.repeat_z = False
        self.page_table.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.pyramid, self.grid = pyramid, grid
        self.free = list(range(self.slots))[::-1]
        self.stats["brick_pools"] += 1

    def update(self, camera: Camera, size: tuple[int, int], extent, step: float, visible=None,
               full_resolution: bool = False, strict: bool = False) -> BrickFrame:
        """Chooses this frame's bricks, uploads those not resident and rewrites the page table;
        warns where the pool holds less than the view asks for (raises GpuError where ``strict``)."""
        pyramid = self.pyramid
        plan = plan_frame(pyramid, camera, size, extent, step, self.slots, visible, full_resolution)
        needed = set(plan.bricks)
        coarsest = len(pyramid.levels) - 1
        deadline = None if self.progressive is None else time.perf_counter() + self.progressive
        uploaded = uploaded_bytes = pending = finer = built = 0
        slot_of: dict[tuple, int] = {}
        # a final frame builds the finest first (building them builds what coarser ones read); a
        # progressive one goes coarsest first, so that a frame cut short still covers the view
        for key in sorted(plan.bricks, key=lambda key: key[0], reverse=deadline is not None):
            slot = self.resident.get(key)
            in_time = deadline is None or time.perf_counter() < deadline
            # past the slice (one finer brick at least, so every frame gets further), the coarser
            # brick it lies in stands in for it this frame
            if slot is None and not in_time and key[0] < coarsest and finer:
                pending += 1
                continue
            # a progressive frame builds, while its time lasts (one brick at least), only what
            # one halving of voxels already there makes (a coarse brick over unbuilt levels
            # would read all the data beneath it)
            build = deadline is None or ((in_time or not built) and pyramid.is_cheap(*key))
            if slot is None or (key in self.previews and (build or pyramid.is_built(*key))):
                if slot is None:
                    finer += key[0] < coarsest
                    slot = self._take_slot(needed)
                if build:
                    voxels, exact = pyramid.brick(*key), True
                    built += 1
                else:
                    voxels, exact = pyramid.preview(*key), pyramid.is_built(*key)
                x, y, z = self.slot_origin(slot)
                self.atlas.write(np.ascontiguousarray(voxels),
                                 viewport=(x, y, z, SLOT_VOXELS, SLOT_VOXELS, SLOT_VOXELS), alignment=1)
                self.resident[key] = slot
                (self.previews.discard if exact else self.previews.add)(key)
                uploaded += 1
                uploaded_bytes += voxels.nbytes
            slot_of[key] = slot
        shown = [key for key in plan.bricks if key in slot_of]
        for key in shown:
            self.resident.move_to_end(key)
        slots = [slot_of[key] for key in shown]
        if uploaded:
            pyramid.save()
        check_gl(self.ctx, f"uploading {uploaded} bricks of {pyramid.name}")
        entries = self.page_entries(slots, shown)
        data = page_table(pyramid, shown, entries).tobytes()
        if data != self._page_key:
            self.page_table.write(data, alignment=1)
            self._page_key = data
        self.stats["bricks_uploaded"] += uploaded
        warning = None
        if plan.coarsened:
            need = (f"{pyramid.name}: the view needs at least {plan.wanted} bricks, the GPU brick pool holds "
                    f"{self.slots} ({self.memory.describe()})")
            if strict:
                raise GpuError(f"{need} and downsampling is off")
            warning = f"{need}: rendering coarser levels where they do not fit"
            warnings.warn(warning, VolRayWarning, stacklevel=6)  # at the caller of Raycaster.render
            self.stats["coarsened_frames"] += 1
        previews = len(needed & self.previews)
        self.last_frame = BrickFrame(plan, uploaded, uploaded_bytes, len(self.resident), self.slots, warning,
                                     pending, previews)
        return self.last_frame

    @property
    def atlas_size(self) -> np.ndarray:
        """The pool's texels per axis (x, y, z)."""
        return np.array(self.grid, dtype=np.float64) * SLOT_VOXELS

    def page_entries(self, slots: list[int], bricks: list[tuple[int, tuple[int, int, int]]]) -> np.ndarray:
        """(n, 4) float32 page-table texels of ``bricks`` in ``slots``: the atlas coordinate of
        level-0 edge 0 through each (its map is edge * level scale + bias), and its level. Slot
        texel j holds the level's voxel brick * B - 1 + j, and the level's edge k lies at
        level-0 edge offset + factor * k."""
        levels = np.array([level for level, _ in bricks], np.int64)
        index = np.array([brick for _, brick in bricks], np.float64).reshape(-1, 3)
        slot = np.array(slots, np.int64)
        gx, gy, _ = self.grid
        slot_xyz = np.stack([slot % gx, (slot // gx) % gy, slot // (gx * gy)], axis=1).astype(np.float64)
        factor = np.array([level.factor for level in self.pyramid.levels], np.float64)[levels]
        offset = np.array([level.offset for level in self.pyramid.levels], np.float64)[levels]
        entries = np.empty((len(bricks), 4), np.float64)
        entries[:, :3] = (slot_xyz * SLOT_VOXELS - index * BRICK_VOXELS + 1.0 - offset / factor) / self.atlas_size
        entries[:, 3] = levels
        return entries.astype(np.float32)

    def uniforms(self, extent) -> dict[str, object]:
        """bricks.glsl's uniforms for a box of ``extent`` (the per-level arrays: level_arrays)."""
        pyramid = self.pyramid
        return {"u_brick_edges": tuple(float(n / e) for n, e in zip(pyramid.dims, extent, strict=True)),
                "u_brick_cells": tuple(float(n - 1) for n in pyramid.cells),
                "u_atlas_size": tuple(float(n) for n in self.atlas_size)}

    def level_arrays(self) -> dict[str, np.ndarray]:
        """u_level_scale: atlas coordinates per level-0 voxel edge, 1 / (factor * atlas size)."""
        scale = np.zeros((MAX_LEVELS, 3))
        for k, level in enumerate(self.pyramid.levels):
            scale[k] = 1.0 / (np.array(level.factor) * self.atlas_size)
        return {"u_level_scale": scale}

    def _take_slot(self, needed: set) -> int:
        if self.free:
            return self.free.pop()
        for key in self.resident:  # least recently used first
            if key not in needed:
                self.previews.discard(key)
                return self.resident.pop(key)
        raise GpuError("the brick pool is full of this frame's bricks")  # plan_frame keeps within slots

    def slot_index(self, slot: int) -> tuple[int, int, int]:
        gx, gy, _ = self.grid
        return slot % gx, (slot // gx) % gy, slot // (gx * gy)

    def slot_origin(self, slot: int) -> tuple[int, int, int]:
        return tuple(n * SLOT_VOXELS for n in self.slot_index(slot))

    def release(self) -> None:
        for texture in (self.atlas, self.page_table):
            if texture is not None:
                texture.release()
        self.atlas = self.page_table = None
        self.pyramid = None
        self.grid = (0, 0, 0)
        self.resident.clear()
        self.previews.clear()
        self.free = []
        self._page_key = None


def _slot_grid(wanted: int, most: int, per_axis: int) -> tuple[int, int, int]:
    """Slots per axis (x, y, z), near a cube: at least ``wanted`` where ``most`` allows, never
    more than ``most``, at most ``per_axis`` a side."""
    if min(wanted, most) <= 0:
        return (0, 0, 0)
    gx = int(round(wanted ** (1 / 3)))
    gx = min(per_axis, gx + (gx ** 3 < wanted))
    gy = min(per_axis, int(np.ceil(np.sqrt(wanted / gx))))
    gz = min(per_axis, -(-wanted // (gx * gy)))
    for axis in (2, 1, 0):
        grid = [gx, gy, gz]
        while int(np.prod(grid)) > most and grid[axis] > 1:
            grid[axis] -= 1
        gx, gy, gz = grid
    return gx, gy, gz
