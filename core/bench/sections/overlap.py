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
           f"enters and leaves, both volumes' channels mixed inside it) against their separate frames: "
           f"{result.settings}; the frame's step is the small volume's, {result.frame_samples} samples over the "
           f"frame's diagonal. Timed interleaved at {size_text(result.size)}, median of {result.repeats}.\n",
           table(["frame", "frame, ms"], [[t.frame, charts.fmt_ms(t.frame_ms)] for t in result.timings]),
           caption(results.machine) + "\n",
           f"The frame costs {result.over_separate:.2f}x the sum of the two separate frames at their own samples "
           f"and {result.over_separate_at_frame_samples:.2f}x that sum with the big one at the frame's samples. "
           f"Along the big one, the frame's finer step costs {ms[BIG_FINE] / ms['big alone']:.2f}x its own frame, "
           f"and marching it at that step as a channel without empty-space skipping (as a frame of several does) "
           f"{ms[MIXTURE] / ms[BIG_FINE]:.2f}x the big one's frame at that step. The frame is "
           f"{ms['both in one frame'] / (ms[MIXTURE] + ms['small alone']):.2f}x that channel frame and the small "
           f"one's together: every sample of the frame reads both volumes' textures and classifies both channels "
           f"(the absent one's count for nothing; branching around them cost more on llvmpipe), and each ray is "
           f"split into pieces where the small one enters and leaves. A step per piece (each volume's own outside "
           f"the others) would remove the first factor."]
    return "\n".join(out)


SECTION = BenchSection(name="overlap", number=16, title="Overlapping volumes in one integral",
                       measure=lambda ctx, done: run(ctx), text=_text)
