"""Section 16: overlapping volumes: one volume inside another against their separate frames
(core/bench/overlap.py)."""

from __future__ import annotations

from collections.abc import Mapping

from .. import charts
from ..machine import caption
from ..overlap import BIG_FINE, MIXTURE, SMALL_SIDE, SMALL_TURN, run
from ..page import not_measured, size_text, table
from ..results import OverlapSection, Results, Section
from ..section import BenchSection


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    if not isinstance(result, OverlapSection) or not result.ok:
        return not_measured(result, "The overlap section")
    ms = {timing.frame: timing.frame_ms for timing in result.timings}
    out = [f"A small volume ({result.small}, its box {SMALL_SIDE:g} of the big one's side, turned {SMALL_TURN:g} rad) "
           f"inside a big one ({result.big}), in one integral (core/scene.py: the ray split where the small one "
           f"enters and leaves, both volumes' channels mixed inside it, each piece marched at the step of the finest "
           f"volume in it) against their separate frames: {result.settings}; the small volume's step is the finer, "
           f"{result.frame_samples} samples over the frame's diagonal. Timed interleaved at {size_text(result.size)}, "
           f"median of {result.repeats}.\n",
           table(["frame", "frame, ms"], [[t.frame, charts.fmt_ms(t.frame_ms)] for t in result.timings]),
           caption(results.machine) + "\n",
           f"The frame costs {result.over_separate:.2f}x the sum of the two separate frames at their own samples "
           f"({result.over_separate_at_frame_samples:.2f}x that sum with the big one at the frame's finest samples, "
           f"{ms[BIG_FINE] / ms['big alone']:.2f}x its own frame, the price of one step for the whole frame). "
           f"Outside the small one's box the big one is sampled at its own step (the COUNT_WORK build counts its "
           f"fetches there as its own frame's: tests/test_overlap.py). Marching it as a channel without "
           f"empty-space skipping, as a frame of several does, costs {ms[MIXTURE] / ms['big alone']:.2f}x its own "
           f"frame; the frame is {ms['both in one frame'] / (ms[MIXTURE] + ms['small alone']):.2f}x that channel "
           f"frame and the small one's together: every sample reads every volume's texture and classifies every "
           f"channel (an absent volume's count for nothing; a branch around an absent volume's fetch, though "
           f"uniform over a piece, made the frame slower on llvmpipe, which runs a branch's body under a lane "
           f"mask), and each ray through the small box is split into three pieces."]
    return "\n".join(out)


SECTION = BenchSection(name="overlap", number=16, title="Overlapping volumes in one integral",
                       measure=lambda ctx, done: run(ctx), text=_text)
