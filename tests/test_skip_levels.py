"""Free bricks (core/occupancy.py): empty, and empty over their 26 neighbours' ranges as well,
so that a segment that leaves them adds nothing and the ray caster jumps them without a fetch."""

from __future__ import annotations

import numpy as np

from core.occupancy import EMPTY, FREE, VISIBLE, skip_levels

# extinction over 11 table nodes s = 0, 0.1, ..., 1: visible at s = 0.5 only
EXTINCTION = np.where(np.arange(11) == 5, 1.0, 0.0)


def test_a_brick_next_to_a_range_that_crosses_the_visible_value_is_not_free():
    lo = np.zeros((3, 3, 6))
    hi = np.zeros((3, 3, 6))
    lo[1, 1, 0] = hi[1, 1, 0] = 0.2  # each alone misses s = 0.5, the two together span it
    lo[1, 1, 1] = hi[1, 1, 1] = 0.8
    levels = skip_levels(lo, hi, (0.0, 1.0), EXTINCTION)
    assert not (levels == VISIBLE).any()
    # x = 0 .. 2 see the pair (0.2 .. 0.8 spans 0.5); x = 3 and on see only zeros
    assert (levels[:, :, :3] == EMPTY).all() and (levels[:, :, 3:] == FREE).all()


def test_the_neighbours_of_a_visible_brick_are_empty_not_free_up_to_the_edge():
    lo = np.zeros((4, 4, 4))
    hi = np.zeros((4, 4, 4))
    hi[0, 0, 0] = 0.5  # a corner brick is visible
    levels = skip_levels(lo, hi, (0.0, 1.0), EXTINCTION)
    assert levels[0, 0, 0] == VISIBLE
    assert (levels[:2, :2, :2][levels[:2, :2, :2] != VISIBLE] == EMPTY).all()
    assert (levels[2:] == FREE).all() and (levels[:, 2:] == FREE).all() and (levels[:, :, 2:] == FREE).all()
