"""The cut model (core/cuts.py): kept intervals against brute-force inside tests, the faces the
intervals start on, and the validation of every kind of cut."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.cuts import (
    CAPS,
    FACE_MARGIN,
    MAX_CLIP_PLANES,
    MAX_CROPS,
    MAX_CUTAWAYS,
    MAX_INTERVALS,
    NO_FACE,
    ClipPlane,
    CutBox,
    Cuts,
)
from core.errors import SettingsError


def random_box(rng: np.random.Generator, size: float) -> CutBox:
    """A tilted parallelepiped near the unit box."""
    axes = np.diag(rng.uniform(0.5, 1.0, 3) * size) + rng.uniform(-0.3, 0.3, (3, 3)) * size
    return CutBox(tuple(rng.uniform(0.2, 0.8, 3)), tuple(tuple(a) for a in axes))


def random_cuts(rng: np.random.Generator) -> Cuts:
    planes = tuple(ClipPlane(tuple(rng.uniform(0.2, 0.8, 3)), tuple(rng.normal(size=3)))
                   for _ in range(rng.integers(0, 3)))
    crops = tuple(random_box(rng, 0.6) for _ in range(rng.integers(0, 2)))
    cutaways = tuple(random_box(rng, 0.25) for _ in range(rng.integers(1, MAX_CUTAWAYS + 1)))
    return Cuts(planes, crops, cutaways)


def inside(cuts: Cuts, points: np.ndarray) -> np.ndarray:
    """Whether each point (..., 3) is kept, by the definitions of the cuts (no ray maths)."""
    kept = np.ones(points.shape[:-1], dtype=bool)
    for plane in cuts.planes:
        kept &= (points - plane.point) @ np.array(plane.normal) >= 0.0
    for box in cuts.crops:
        normals, centres = box.slabs
        kept &= np.all(np.abs(points @ normals.T - centres) <= 1.0, axis=-1)
    for box in cuts.cutaways:
        normals, centres = box.slabs
        kept &= ~np.all(np.abs(points @ normals.T - centres) <= 1.0, axis=-1)
    return kept


def rays(rng: np.random.Generator, count: int):
    origin = rng.uniform(-1.0, 2.0, (count, 3))
    target = rng.uniform(0.3, 0.7, (count, 3))
    direction = target - origin
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return origin, direction, np.zeros(count), np.full(count, 4.0)


def test_intervals_match_inside_tests_of_dense_samples():
    rng = np.random.default_rng(7)
    samples = np.linspace(0.0, 4.0, 4001)
    for _ in range(20):
        cuts = random_cuts(rng)
        origin, direction, t0, t1 = rays(rng, 64)
        spans = cuts.intervals(origin, direction, t0, t1)
        assert spans.shape == (64, MAX_INTERVALS, 2)
        points = origin[:, None, :] + direction[:, None, :] * samples[None, :, None]
        truth = inside(cuts, points)
        within = (samples[None, None, :] >= spans[..., :1]) & (samples[None, None, :] <= spans[..., 1:])
        within &= (spans[..., 0] < spans[..., 1])[..., None]
        found = within.any(axis=1)
        # a sample on a boundary may go either way
        distance = np.abs(samples[None, None, :] - spans.reshape(64, -1)[:, :, None]).min(axis=1)
        decided = distance > 1e-9
        assert np.array_equal(found[decided], truth[decided])
        assert truth.any() and not truth.all()  # the cuts do cut these rays
        # in ray order, disjoint
        starts, ends = spans[..., 0], spans[..., 1]
        used = starts < ends
        for i in range(MAX_INTERVALS - 1):
            both = used[:, i] & used[:, i + 1]
            assert np.all(ends[both, i] <= starts[both, i + 1])
            assert not np.any(~used[:, i] & used[:, i + 1])  # empty ones come last


def test_uncut_rays_keep_their_whole_range_with_no_face():
    rng = np.random.default_rng(1)
    origin, direction, t0, t1 = rays(rng, 16)
    kept = Cuts().kept(origin, direction, t0, t1)
    np.testing.assert_array_equal(kept.spans[:, 0], np.stack([t0, t1], axis=1))
    assert np.all(kept.empty[:, 1:])
    assert np.all(kept.face_caps == NO_FACE)
    assert not Cuts()
    assert Cuts(planes=(ClipPlane((0, 0, 0), (1, 0, 0)),))


def test_a_central_cutaway_leaves_two_intervals_starting_on_its_back_face():
    box = CutBox.from_corners((0.3, 0.3, 0.3), (0.7, 0.7, 0.7), cap="grey")
    cuts = Cuts(cutaways=(box,))
    origin = np.array([[0.5, 0.5, 3.0], [0.45, 0.55, 3.0], [0.1, 0.1, 3.0]])
    direction = np.tile([0.0, 0.0, -1.0], (3, 1))
    kept = cuts.kept(origin, direction, np.full(3, 2.0), np.full(3, 3.0))
    np.testing.assert_allclose(kept.spans[:2, 0], [[2.0, 2.3]] * 2)
    np.testing.assert_allclose(kept.spans[:2, 1], [[2.7, 3.0]] * 2)
    assert np.all(kept.face_caps[:2, 0] == NO_FACE)  # starts where the ray enters the volume
    assert np.all(kept.face_caps[:2, 1] == CAPS.index("grey"))
    np.testing.assert_allclose(kept.face_normals[:2, 1], [[0.0, 0.0, 1.0]] * 2)  # facing the origin
    assert kept.empty[2, 1]  # this ray passes beside the box


def test_a_plane_face_faces_the_ray_origin_and_carries_its_cap():
    rng = np.random.default_rng(3)
    plane = ClipPlane((0.5, 0.5, 0.5), (0.2, -0.4, 1.0), cap="tf")
    origin, direction, t0, t1 = rays(rng, 200)
    kept = Cuts(planes=(plane,)).kept(origin, direction, t0, t1)
    on_face = kept.face_caps[:, 0] != NO_FACE
    assert on_face.any() and not on_face.all()
    assert np.all(kept.face_caps[on_face, 0] == CAPS.index("tf"))
    np.testing.assert_allclose(kept.face_normals[on_face, 0], np.tile(-np.array(plane.normal), (on_face.sum(), 1)))
    assert np.all(np.einsum("ij,ij->i", kept.face_normals[on_face, 0], direction[on_face]) < 0.0)
    start = origin + direction * kept.spans[:, 0, :1]
    np.testing.assert_allclose(((start - plane.point) @ np.array(plane.normal))[on_face], 0.0, atol=1e-12)


def test_a_crop_of_the_whole_box_keeps_all_with_no_face():
    extent = np.array([1.0, 0.8, 0.6])
    crop = CutBox.from_fractions((0, 0, 0), (1, 1, 1), extent, cap="grey")
    origin = np.array([[0.5, 0.4, 3.0], [-1.0, 0.3, 0.2]])
    direction = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    t0, t1 = np.array([2.4, 1.0]), np.array([3.0, 2.0])
    kept = Cuts(crops=(crop,)).kept(origin, direction, t0, t1)
    np.testing.assert_allclose(kept.spans[:, 0], np.stack([t0, t1], axis=1), atol=1e-12)
    assert np.all(kept.face_caps == NO_FACE)
    # the face margin is what tells the volume's own faces from a cut's
    assert FACE_MARGIN < 1e-3


def test_keep_faces_of_a_crop_are_its_six_unit_half_spaces():
    box = random_box(np.random.default_rng(5), 0.5)
    faces = Cuts(crops=(box,)).keep_faces
    assert len(faces) == 6
    points = np.random.default_rng(6).uniform(-0.5, 1.5, (2000, 3))
    by_faces = np.all([points @ np.array(n) >= w for n, w, _ in faces], axis=0)
    assert np.array_equal(by_faces, inside(Cuts(crops=(box,)), points))
    assert all(math.isclose(np.linalg.norm(n), 1.0) for n, _, _ in faces)


def test_a_parallel_plane_keeps_all_or_nothing():
    origin = np.array([[0.5, 0.5, 3.0], [0.5, 0.5, 3.0]])
    direction = np.array([[0.0, 0.0, -1.0]] * 2)
    keeps = Cuts(planes=(ClipPlane((0.4, 0.0, 0.0), (1.0, 0.0, 0.0)),)).intervals(origin, direction, 2.0, 3.0)
    loses = Cuts(planes=(ClipPlane((0.6, 0.0, 0.0), (1.0, 0.0, 0.0)),)).intervals(origin, direction, 2.0, 3.0)
    assert np.all(keeps[:, 0, 0] < keeps[:, 0, 1])
    assert np.all(loses[..., 0] >= loses[..., 1])


def test_two_facing_planes_keep_a_slab():
    cuts = Cuts(planes=(ClipPlane((0, 0, 0.4), (0, 0, 1)), ClipPlane((0, 0, 0.6), (0, 0, -1))))
    spans = cuts.intervals(np.array([[0.5, 0.5, 3.0]]), np.array([[0.0, 0.0, -1.0]]), 2.0, 3.0)
    np.testing.assert_allclose(spans[0, 0], [2.4, 2.6])


def test_fractions_scale_by_the_extent():
    box = CutBox.from_fractions((0.5, 0.5, 0.5), (1, 1, 1), (1.0, 0.5, 0.25))
    np.testing.assert_allclose(box.center, (0.75, 0.375, 0.1875))
    np.testing.assert_allclose(np.array(box.axes), np.diag([0.25, 0.125, 0.0625]))


@pytest.mark.parametrize("make, words", [
    (lambda: ClipPlane((0, 0, 0), (0, 0, 0)), "normal must not be zero"),
    (lambda: ClipPlane((0, math.nan, 0), (0, 0, 1)), "finite"),
    (lambda: ClipPlane((0, 0, 0), (0, 0, 1), cap="solid"), "cap must be one of"),
    (lambda: ClipPlane((0, 0), (0, 0, 1)), "3 numbers"),
    (lambda: ClipPlane((0, 0, 1e9), (0, 0, 1)), "beyond"),
    (lambda: CutBox.from_corners((0.5, 0, 0), (0.2, 1, 1)), "increase"),
    (lambda: CutBox.from_fractions((0, 0, 0), (1.5, 1, 1), (1, 1, 1)), "fractions"),
    (lambda: CutBox((0, 0, 0), ((1, 0, 0), (2, 0, 0), (0, 0, 1))), "flat"),
    (lambda: CutBox((0, 0, 0), ((1, 0, 0), (0, 1, 0))), "three vectors"),
    (lambda: Cuts(planes=tuple(ClipPlane((0, 0, 0), (0, 0, 1)) for _ in range(MAX_CLIP_PLANES + 1))), "at most"),
    (lambda: Cuts(crops=tuple(CutBox.from_corners((0, 0, 0), (1, 1, 1)) for _ in range(MAX_CROPS + 1))), "at most"),
    (lambda: Cuts(cutaways=tuple(CutBox.from_corners((0, 0, 0), (1, 1, 1)) for _ in range(MAX_CUTAWAYS + 1))),
     "at most"),
    (lambda: Cuts(planes=(CutBox.from_corners((0, 0, 0), (1, 1, 1)),)), "ClipPlane"),
])
def test_malformed_cuts_are_settings_errors(make, words):
    with pytest.raises(SettingsError, match=words):
        make()


def test_make_request_carries_cuts_and_refuses_other_values():
    from scenes import sharp_tf

    from core.builtin import builtin_volume
    from core.camera import Camera
    from core.request import make_request

    volume = builtin_volume("sphere", dims=(8, 8, 8))
    camera = Camera.orthographic((0.5, 0.5, 3.0), (0.5, 0.5, 0.5), (0.0, 1.0, 0.0), 1.2)
    cuts = Cuts(planes=(ClipPlane((0.5, 0.5, 0.5), (0, 0, 1)),))
    assert make_request(volume, sharp_tf(), camera, cuts=cuts).cuts == cuts
    assert make_request(volume, sharp_tf(), camera).cuts == Cuts()
    with pytest.raises(SettingsError, match="core.cuts.Cuts"):
        make_request(volume, sharp_tf(), camera, cuts=(ClipPlane((0.5, 0.5, 0.5), (0, 0, 1)),))


def test_within_drops_the_cuts_that_remove_nothing_of_the_box():
    extent = (1.0, 0.5, 0.25)
    whole = CutBox.from_fractions((0, 0, 0), (1, 1, 1), extent)
    octant = CutBox.from_fractions((0, 0, 0), (0.5, 0.5, 0.5), extent)
    beside = CutBox.from_corners((2.0, 0.0, 0.0), (3.0, 1.0, 1.0))
    outside_plane = ClipPlane((-0.1, 0.0, 0.0), (1.0, 0.0, 0.0))  # keeps all of the box
    cutting_plane = ClipPlane((0.5, 0.0, 0.0), (1.0, 0.0, 0.0))
    cuts = Cuts(planes=(outside_plane, cutting_plane), crops=(whole, octant), cutaways=(beside, octant))
    assert cuts.within(extent) == Cuts(planes=(cutting_plane,), crops=(octant,), cutaways=(octant,))
    assert not Cuts(crops=(whole,), cutaways=(beside,)).within(extent)
    # what it drops changes no ray's kept intervals
    rng = np.random.default_rng(2)
    origin, direction, t0, t1 = rays(rng, 200)
    from core.reference import box_intersection

    t0, t1 = box_intersection(origin, direction, np.array(extent))
    inside_box = t1 > t0
    full, dropped = (c.kept(origin[inside_box], direction[inside_box], t0[inside_box], t1[inside_box])
                     for c in (cuts, cuts.within(extent)))
    np.testing.assert_allclose(full.spans, dropped.spans, atol=1e-12)
    np.testing.assert_array_equal(full.face_caps, dropped.face_caps)
