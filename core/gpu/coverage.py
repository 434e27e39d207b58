"""The pixels a frame can touch: the screen rectangle where the part of the volume's box that
the cuts keep projects. Its rays alone can keep anything, so the ray caster shades only that
rectangle (a scissor) and clears the rest to what a ray that keeps nothing writes; the image is
the same, the work of the other pixels is gone (a crop to an octant, a volume small in the view).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from ..camera import Camera
from ..cuts import Cuts

# a vertex may lie this far (box units) outside a face and still count: only widens the rectangle
VERTEX_SLACK = 1e-9
# a triple of faces whose normals span less than this (|det|) meets in no single point
MIN_DETERMINANT = 1e-12
# pixels added on every side: the shader's float32 rays may land this far from float64's
MARGIN_PIXELS = 1

Rect = tuple[int, int, int, int]  # x, y, width, height from the bottom left, as a GL scissor


def kept_corners(extent: Sequence[float], cuts: Cuts) -> np.ndarray:
    """(n, 3) vertices of the convex polytope the planes and crop boxes keep of the box
    [0, extent] (cutaways only remove, so they are left out: the polytope holds what they
    leave); no rows where it keeps nothing."""
    faces = [(axis_normal, 0.0) for axis_normal in np.eye(3)]
    faces += [(-axis_normal, -float(e)) for axis_normal, e in zip(np.eye(3), extent, strict=True)]
    faces += [(np.array(normal, dtype=np.float64), float(offset)) for normal, offset, _ in cuts.keep_faces]
    normals = np.array([n for n, _ in faces])
    offsets = np.array([w for _, w in faces])
    triples = np.array(list(itertools.combinations(range(len(faces)), 3)))
    matrices = normals[triples]
    solvable = np.abs(np.linalg.det(matrices)) > MIN_DETERMINANT
    points = np.linalg.solve(matrices[solvable], offsets[triples[solvable]][..., None])[..., 0]
    inside = np.all(points @ normals.T >= offsets - VERTEX_SLACK, axis=1)
    return points[inside]


def screen_rect(camera: Camera, extent: Sequence[float], cuts: Cuts, size: tuple[int, int]) -> Rect:
    """The pixels of a ``size`` (W, H) frame whose rays (any sub-pixel offset within the pixel)
    may meet what ``cuts`` keep of the box [0, extent]; width or height 0 where nothing is kept.
    The whole frame where a kept corner lies on or behind the camera's plane (a camera inside or
    beside the kept region: the projection is unbounded there)."""
    width, height = size
    whole = (0, 0, width, height)
    corners = kept_corners(extent, cuts)
    if len(corners) == 0:
        return (0, 0, 0, 0)
    clip = np.column_stack([corners, np.ones(len(corners))]) @ (camera.projection(width / height) @ camera.view).T
    if not np.all(np.isfinite(clip)) or np.any(clip[:, 3] <= 0.0):
        return whole
    ndc = clip[:, :2] / clip[:, 3:4]
    window = (ndc + 1.0) / 2.0 * np.array([width, height])
    lo = np.floor(window.min(axis=0)) - MARGIN_PIXELS
    hi = np.ceil(window.max(axis=0)) + MARGIN_PIXELS
    x0, y0 = (int(v) for v in np.clip(lo, 0, [width, height]))
    x1, y1 = (int(v) for v in np.clip(hi, 0, [width, height]))
    return (x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))


def intersect(a: Rect, b: Rect) -> Rect:
    """The rectangle both cover (width or height 0 where they do not meet)."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    return (x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))
