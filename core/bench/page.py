"""How the benchmark page writes figures, tables and chart links: the formatting every
section's text shares (core/bench/sections/)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from .config import BENCH_SHADING
from .results import Outcome, Status


def figure(x: float | None, digits: int = 3) -> str:
    """A measured figure to ``digits`` significant digits; n/a when there is none."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def fps_text(x: float) -> str:
    return f"{x:.3g}" if x < 100 else f"{x:.0f}"


def samples_text(x: float | None, limit: int | None = None) -> str:
    """A sample count; where none reached the target, '> limit' (the most tried)."""
    if x is None:
        return f"> {limit}" if limit else "not reached"
    return f"{x:.0f}"


def size_text(size) -> str:
    return f"{size[0]}x{size[1]}"


def chart_link(charts_by_name: Mapping[str, str], name: str, alt: str) -> str:
    """The chart ``name`` as an image line, or nothing where this run drew none."""
    return f"![{alt}]({charts_by_name[name]})\n" if name in charts_by_name else ""


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def not_measured(outcome: Outcome, name: str) -> str:
    """The line that stands for what a run did not measure, with the reason."""
    why = f"failed: {outcome.reason}" if outcome.status is Status.FAILED else outcome.reason or "not run"
    return f"_{name} was not measured in this run: {why}._\n"


def sci(x: float) -> str:
    """2e-4 for 0.0002: the reference tolerance as the docs write it."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def fraction(x: float) -> str:
    """1/4 for 0.25: the sharpness sweep's peak half-widths."""
    return f"1/{round(1 / x)}"


def lighting_line() -> str:
    """The line under the heading of a section whose frames are all lit as BENCH_SHADING says."""
    lighting = "unlit" if BENCH_SHADING == "none" else BENCH_SHADING
    return f"_Lighting: {lighting} (`{BENCH_SHADING}`, every frame of this section)._\n"
