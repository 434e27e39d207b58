"""A benchmark section as one registered object: how it measures, what it writes on the page
(docs/BENCHMARKS.md), the charts it draws and the rows it adds to the page's summary. Every
section is one module of core/bench/sections/ that defines ``SECTION``; the run, the page, the
charts, results.json and ``--sections`` all read the registry (``registered``), so adding a
section is adding that one file."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the context imports the datasets; a section module need not
    from .context import BenchContext
    from .results import Results, Section

SummaryRow = tuple[str, str, str]  # criterion, winner, evidence


def _no_charts(result: Section, folder: Path) -> dict[str, Path]:
    return {}


def _no_summary(result: Section) -> list[SummaryRow]:
    return []


@dataclass(frozen=True)
class BenchSection:
    """name: its key in results.json and in ``--sections``. number: its place, on the page
    (``## number. title``) and in the run; a section may read the results of those before it.
    measure(ctx, done): its typed result (core/bench/results.py; ``done``: the results so far,
    by name). text(result, results, charts_by_name): its page text below the heading, from
    its result (and, where it needs them, the run's other results). lit: its frames
    are all lit as config.BENCH_SHADING says, and the page says so under the heading (a section
    that lights its frames otherwise says so in its text). charts(result, folder): the PNGs it
    wrote, by chart name; chart_links: the page's "Charts:" line's text for each. summary(result):
    its rows of "Which mode wins on what"."""

    name: str
    number: int
    title: str
    measure: Callable[[BenchContext, Mapping[str, Section]], Section]
    text: Callable[[Section, Results, Mapping[str, str]], str]
    lit: bool = True
    charts: Callable[[Section, Path], dict[str, Path]] = _no_charts
    chart_links: Mapping[str, str] = field(default_factory=dict)
    summary: Callable[[Section], list[SummaryRow]] = _no_summary

    @property
    def heading(self) -> str:
        return f"## {self.number}. {self.title}"


@cache
def registered() -> tuple[BenchSection, ...]:
    """Every section of core/bench/sections/, in order of ``number``."""
    from . import sections

    found = [importlib.import_module(f"{sections.__name__}.{module.name}").SECTION
             for module in pkgutil.iter_modules(sections.__path__)]
    found.sort(key=lambda section: section.number)
    for key in ("name", "number"):
        values = [getattr(section, key) for section in found]
        if len(set(values)) != len(values):
            raise RuntimeError(f"two bench sections share a {key}: {values}")
    return tuple(found)


def names() -> tuple[str, ...]:
    """The sections' names, in their order (what ``--sections`` accepts)."""
    return tuple(section.name for section in registered())
