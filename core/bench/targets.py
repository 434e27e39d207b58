"""The performance targets, judged from one run's results: each is met or missed by the measured
ratio (the worst case over the scenes it covers), or not measured, with the reason. The bounds
below are the only figures typed here."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from .results import Breakdown, Section, ShadingSection, Versus, VersusRow

# the bounds: ours / VTK, preint / post, ours / ceiling (at least), phong / unlit
PREINT_OVER_VTK_DENSE = 0.5
PREINT_OVER_VTK_SKIPPING = 0.25
PREINT_OVER_POST = 1.05
OF_CEILING = 0.6
PHONG_OVER_UNLIT = 1.5


@dataclass(frozen=True)
class Target:
    key: str  # one of TARGET_KEYS
    name: str
    limit: float  # the bound
    at_most: bool  # the ratio must stay at or below ``limit`` (else at or above)
    measured: float | None  # the worst case; None: not measured
    where: str  # the worst case's scene, or why nothing was measured

    @property
    def bound(self) -> str:
        return f"{'<=' if self.at_most else '>='} {self.limit:g}"

    def meets(self, ratio: float) -> bool:
        return ratio <= self.limit if self.at_most else ratio >= self.limit

    @property
    def met(self) -> bool | None:
        """None: not measured."""
        return None if self.measured is None else self.meets(self.measured)

    @property
    def verdict(self) -> str:
        return "not measured" if self.met is None else "met" if self.met else "missed"

    def measured_text(self, digits: int = 3) -> str:
        """The measured ratio with as many digits as it takes for the printed figure to give the
        same verdict (1.0504 against <= 1.05 prints 1.0504, not 1.05)."""
        if self.measured is None:
            return "n/a"
        text = f"{self.measured:.{digits}g}"
        while self.meets(float(text)) != self.met and digits < 17:
            digits += 1
            text = f"{self.measured:.{digits}g}"
        return text


TARGET_KEYS = ("dense", "skipping", "preint_post", "ceiling", "phong")


def _judge(key: str, name: str, cases: Iterable[tuple[str, float | None]], bound: float, at_most: bool,
           why_none: str) -> Target:
    """The worst of ``cases`` (scene, ratio) against ``bound``."""
    measured = [(where, ratio) for where, ratio in cases if ratio is not None]
    if not measured:
        return Target(key, name, bound, at_most, None, why_none)
    where, worst = (max if at_most else min)(measured, key=lambda case: case[1])
    return Target(key, name, bound, at_most, worst, where)


def _scene(row: VersusRow) -> str:
    return f"{row.title}, skipping {'on' if row.skipping else 'off'}"


def evaluate(versus: Section, shading: Section) -> list[Target]:
    """The targets, in a fixed order, from the side-by-side (section versus) and the shading
    section's costs."""
    rows = versus.measured if isinstance(versus, Versus) and versus.ok else []
    if rows:
        why_versus, why_vtk = "no such scene measured", versus.vtk or "no such scene measured"
    else:
        why_versus = why_vtk = versus.reason or "not run"

    def over_vtk(pick: Callable[[VersusRow], bool]) -> list[tuple[str, float | None]]:
        return [(_scene(r), r.over_vtk("preint")) for r in rows if pick(r)]

    costs = shading.costs if isinstance(shading, ShadingSection) and shading.ok else []
    return [
        _judge("dense", "preint frame / VTK's on Bucky (dense)", over_vtk(lambda r: r.dataset == "bucky"),
               PREINT_OVER_VTK_DENSE, True, why_vtk),
        _judge("skipping", "preint frame / VTK's on Daisy with skipping",
               over_vtk(lambda r: r.dataset == "daisy" and r.skipping), PREINT_OVER_VTK_SKIPPING, True, why_vtk),
        _judge("preint_post", "preint frame / post frame",
               [(_scene(r), r.frame_ms["preint"] / r.frame_ms["post"]) for r in rows], PREINT_OVER_POST, True,
               why_versus),
        _judge("ceiling", "samples per second / the fetch ceiling's",
               [(f"{_scene(r).split(',')[0]}, {c}", r.of_ceiling(c)) for r in rows if not r.skipping
                for c in r.all_fetches_ms], OF_CEILING, False, why_versus),
        _judge("phong", "phong frame / unlit frame (shading section)",
               [(row.title, row.modes["phong"].ratio) for row in costs if "phong" in row.modes],
               PHONG_OVER_UNLIT, True, shading.reason or "no dataset measured"),
    ]


def what_is_left(targets: list[Target], versus: Versus | None, breakdown: Breakdown | None) -> list[str]:
    """One sentence per missed target of the side-by-side: how far the frame is from it, and
    where the breakdown (section 10) puts the time that is not fetching, all from this run."""
    rows = versus.measured if isinstance(versus, Versus) and versus.ok else []
    parts = {(r.dataset, r.classification): r for r in breakdown.rows} if isinstance(breakdown, Breakdown) else {}
    lines = []

    def spent(dataset: str, classification: str) -> str:
        part = parts.get((dataset, classification))
        if part is None:
            return "the breakdown did not measure this scene"
        return (f"the breakdown (section 10) puts {classification}'s {part.frame_ms:.1f}-ms frame at "
                f"fetch {part.percent(part.part_ms['fetch']):.0f}%, classification "
                f"{part.percent(part.part_ms['classification']):.0f}%, compositing "
                f"{part.percent(part.part_ms['compositing']):.0f}%, loop control {part.percent(part.loop_ms):.0f}%")

    for target in targets:
        if target.met is not False or target.key == "phong":
            continue
        if target.key in ("dense", "skipping"):
            wanted = [r for r in rows if r.vtk_ms and r.dataset == ("bucky" if target.key == "dense" else "daisy")
                      and (target.key == "dense" or r.skipping)]
            for r in wanted:
                frame, bound = r.frame_ms["preint"], target.limit * r.vtk_ms
                if r.skipping:  # below the every-sample ceiling already: what skipping left
                    context = (f"skipping leaves it {frame / r.all_fetches_ms['preint']:.0%} of the "
                               f"{r.all_fetches_ms['preint']:.1f} ms with every sample fetched and no early "
                               f"termination (the fetch ceiling of those samples: {r.ceiling_ms:.1f} ms)")
                else:
                    context = (f"fetching alone (the ceiling, every sample) is {r.ceiling_ms:.1f} ms, "
                               f"{r.ceiling_ms / r.vtk_ms:.2f} of VTK's frame")
                lines.append(f"{target.name}, {_scene(r)}: the frame would have to lose {frame - bound:.1f} of its "
                             f"{frame:.1f} ms; {context}; {spent(r.dataset, 'preint')}.")
        elif target.key == "preint_post":
            for dataset in sorted({r.dataset for r in rows}):
                post, pre = parts.get((dataset, "post")), parts.get((dataset, "preint"))
                if post and pre:
                    lines.append(f"{target.name}, {dataset}: classification costs "
                                 f"{pre.part_ms['classification']:.1f} ms pre-integrated (one bilinear read of "
                                 f"the 2D table) and {post.part_ms['classification']:.1f} ms post-classified "
                                 f"(one linear read and an exp) in the breakdown, whose whole frames are "
                                 f"{pre.frame_ms:.1f} and {post.frame_ms:.1f} ms.")
        elif target.key == "ceiling":
            for r in rows:
                if r.skipping:
                    continue
                worst = min(r.all_fetches_ms, key=r.of_ceiling)
                lines.append(f"{target.name}, {r.title}: {1 - r.of_ceiling(worst):.0%} of {worst}'s frame with "
                             f"every sample fetched is not the ceiling's fetching; {spent(r.dataset, worst)}.")
    return lines
