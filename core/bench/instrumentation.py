"""The benchmark's instrumented builds of the ray caster (core/bench/shaders/march_hooks.glsl:
work counters and the breakdown's ablations) and its own programs (the ceiling), compiled from
the bench's shader folder before the shipped one; the shipped shaders hold none of it."""

from __future__ import annotations

import numpy as np

from ..request import RenderRequest
from ..shaders import Instrumentation, shader_folder

BENCH_SHADERS = shader_folder("bench")
PROGRAMS = Instrumentation((), BENCH_SHADERS)  # the bench's own programs, no extra #defines
COUNT_WORK = Instrumentation(("COUNT_WORK",), BENCH_SHADERS)
FETCHES, RAY0_FETCHES, SEGMENTS, JUMPS = range(4)  # the channels of work_counts()
# COUNT_WORK with the classification table reads (a channel's segment each) in RAY0_FETCHES' place
COUNT_TABLE_READS = Instrumentation(("COUNT_WORK", "COUNT_TABLE_READS"), BENCH_SHADERS)
TABLE_READS = RAY0_FETCHES


def instrumented(*defines: str) -> Instrumentation:
    """The ray caster built with the bench's hooks and ``defines`` (COUNT_WORK, ABLATE_*)."""
    return Instrumentation(tuple(defines), BENCH_SHADERS)


def read_target(fbo) -> np.ndarray:
    """The float32 (H, W, 4) pixels of ``fbo``, row 0 at the bottom (as GL writes them)."""
    width, height = fbo.size
    return np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(height, width, 4).copy()


def work_counts(rc, request: RenderRequest, size: tuple[int, int], depth: np.ndarray | None = None,
                build: Instrumentation = COUNT_WORK) -> np.ndarray:
    """The COUNT_WORK build of ``rc.render_request``: per pixel (H, W, 4) float32 totals over its
    rays of volume fetches, fetches of ray 0 (table reads, TABLE_READS, in the build
    COUNT_TABLE_READS), segments classified and empty bricks jumped (the channels FETCHES ..
    JUMPS), row 0 at the top as render_request's image."""
    fbo = rc.target(size)
    rc.draw_request(fbo, request, depth, build)
    return read_target(fbo)[::-1].copy()


def fragments_shaded(rc, request: RenderRequest, size: tuple[int, int]) -> int:
    """How many fragments the GPU shades drawing ``request`` at ``size`` (a samples-passed
    query around rc.draw_request: the pixels whose rays are set up at all). A first draw
    outside the query makes the frame's tables, whose builds draw fragments too."""
    fbo = rc.target(size)
    rc.draw_request(fbo, request)
    query = rc.ctx.query(samples=True)
    with query:
        rc.draw_request(fbo, request)
    return int(query.samples)
