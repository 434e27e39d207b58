"""Section 14: the cost of each visible channel: frames of 1, 2, 4 and 8 channels and of 4 with
some hidden, as ratios to the one-channel frame, with their counted work (core/bench/channels.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts
from ..channels import CLASSIFICATIONS, FRAMES, run
from ..machine import caption
from ..page import chart_link, not_measured, size_text, table
from ..results import ChannelCost, Results, Section
from ..section import BenchSection

# the most a frame of FOUR_CHANNELS channels, all shown, may cost against one channel's
FOUR_CHANNELS, FOUR_CHANNEL_BOUND = 4, 2.5


def _name(channels: int, hidden: int) -> str:
    if channels == 1:
        return "1 (the plain volume)"
    return f"{channels}" if hidden == 0 else f"{channels}, {hidden} hidden"


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    if not isinstance(result, ChannelCost) or not result.ok:
        return not_measured(result, "The channels section")
    out = [f"One field ({result.volume}, TF {result.tf}) as a plain one-channel volume and as identical channels, "
           f"each shown channel of weight 1 / (channels shown): media extinctions add, so every frame is the same image "
           f"(largest difference of a pixel from the one-channel frame's: {max(f.difference for f in result.frames):.1e}) "
           f"and marches the same segments; what differs is the channels classified per segment. The frames "
           f"({result.settings}) are timed interleaved on one GL context at {size_text(result.size)}, median of "
           f"{result.repeats}, each as a ratio to the one-channel frame of the same classification and skipping; "
           f"fetches, segments and table reads (a channel's segment each) are counted over the same image "
           f"(the COUNT_WORK builds).\n"]
    modes = [(c, skipping) for c in CLASSIFICATIONS for skipping in (True, False)]
    rows = []
    for channels, hidden in FRAMES:
        frames = [result.frame(channels, hidden, c, skipping) for c, skipping in modes]
        if any(f is None for f in frames):
            continue
        one = result.frame(1, 0, CLASSIFICATIONS[-1], True)
        counted = result.frame(channels, hidden, CLASSIFICATIONS[-1], True)
        rows.append([_name(channels, hidden), *(f"{f.ratio:.2f}" for f in frames),
                     f"{counted.fetches / one.fetches:.2f}", f"{counted.segments / one.segments:.2f}",
                     f"{counted.table_reads / counted.segments:.2f}"])
    out.append(table(["channels", *(f"time, {c}, skipping {'on' if s else 'off'}" for c, s in modes),
                      f"fetches / one channel's ({CLASSIFICATIONS[-1]}, skipping on)", "segments / one channel's",
                      "table reads per segment"], rows))
    four = [result.frame(FOUR_CHANNELS, 0, c, s) for c, s in modes]
    hidden = [result.frame(FOUR_CHANNELS, FOUR_CHANNELS - 1, c, s) for c, s in modes]
    if all(four) and all(hidden):
        worst = max(four, key=lambda f: f.ratio)
        worst_hidden = max(hidden, key=lambda f: f.ratio)
        verdict = "within" if worst.ratio <= FOUR_CHANNEL_BOUND else "**above**"
        out.append(f"\nA frame of {FOUR_CHANNELS} channels, all shown, costs at most {worst.ratio:.2f}x the one-channel "
                   f"frame ({worst.classification}, skipping {'on' if worst.skipping else 'off'}): {verdict} the "
                   f"{FOUR_CHANNEL_BOUND:g}x bound. With {FOUR_CHANNELS - 1} of them hidden it costs at most "
                   f"{worst_hidden.ratio:.2f}x: a hidden channel is not compiled into the frame's program "
                   f"(`EMITTING_CHANNELS`, addon/shaders/channels.glsl), so it costs no table read; the one fetch "
                   f"of a sample still reads every channel of its texture.\n")
    out.append(caption(results.machine) + "\n")
    out.append(chart_link(charts_by_name, "channels", "frame time against the channels shown"))
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, ChannelCost) and result.ok and result.frames):
        return {}
    return {"channels": charts.channel_costs(result, folder / "channels.png", list(FRAMES))}


SECTION = BenchSection(
    name="channels", number=14, title="Channels: the cost of each visible channel",
    measure=lambda ctx, done: run(ctx), text=_text,
    charts=_charts, chart_links={"channels": "channels"},
)
