"""The report's charts (PNG, matplotlib, headless). One function per chart; each takes the
section's typed result (core/bench/results.py) and the output path, and draws only what the
results hold."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ESTIMATE_CLOSE
from .results import (
    AccuracyScene,
    AdaptivePreint,
    AdaptiveSteps,
    Ceiling,
    ChannelCost,
    CutsSection,
    Editing,
    EstimatePoint,
    Headline,
    HoldsRange,
    Peer,
    ShadingSection,
    Stability,
    Table1,
    Versus,
)

DPI = 110
COLORS = {"post": "#d62728", "preint": "#1f77b4", "preint-approx": "#2ca02c", "post+taylor": "#ff9896",
          "preint+taylor": "#aec7e8", "preint-approx+taylor": "#98df8a"}
MARKERS = {"post": "o", "preint": "s", "preint-approx": "^"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")  # no display here, and none wanted
    import matplotlib.pyplot as plt

    return plt


def _style(label: str) -> dict:
    base = label.split("+")[0]
    return {"color": COLORS.get(label, "#555555"), "marker": MARKERS.get(base, "o"),
            "linestyle": "--" if "taylor" in label else "-", "markersize": 4, "linewidth": 1.4}


def _plain_log(ax, axes: str = "xy") -> None:
    """Log axes labelled 16, 100, 1000 rather than 1.6 x 10^1."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for name in axes:
        axis = ax.xaxis if name == "x" else ax.yaxis
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    _plt().close(fig)
    return path


def _rgb(image: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA over black, for display."""
    return np.clip(np.asarray(image)[..., :3], 0.0, 1.0)


def gallery(images: dict[str, tuple[str, np.ndarray]], path: Path) -> Path:
    plt = _plt()
    n = len(images)
    fig, axes = plt.subplots(1, n, figsize=(2.4 * n, 2.7), squeeze=False)
    for ax, (title, image) in zip(axes[0], images.values(), strict=True):
        ax.imshow(_rgb(image))
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    fig.suptitle("The datasets with their transfer functions (pre-integrated, FTB)", fontsize=9)
    return _save(fig, path)


def table1_ratios(table1: Table1, path: Path) -> Path:
    plt = _plt()
    ratios = table1.ratios
    fig, axes = plt.subplots(1, len(ratios), figsize=(4.2 * len(ratios), 3.4), squeeze=False)
    for ax, r in zip(axes[0], ratios.values(), strict=True):
        keys = list(r.per_dataset)
        x = np.arange(len(keys))
        ours = [r.per_dataset[k].ours for k in keys]
        paper = [r.per_dataset[k].paper for k in keys]
        ax.bar(x - 0.2, ours, 0.4, label="ours (this machine)", color="#1f77b4")
        ax.bar(x + 0.2, paper, 0.4, label="paper (GeForce 560, another machine)", color="#bbbbbb")
        ax.axhline(1.0, color="k", linewidth=0.8)
        ax.set_xticks(x, keys, rotation=30, fontsize=8)
        ax.set_title(r.what, fontsize=9)
        ax.set_ylabel("ratio of fps (geometric mean of 4 pairs)", fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Table 1: the ratios that carry over between machines", fontsize=10)
    return _save(fig, path)


def accuracy_scene(scene: AccuracyScene, target: float, size: list[int], timing_size: list[int],
                   path: Path) -> Path:
    """Left: error against frame time, every mode and sample count, the Pareto front. Right:
    error against samples, the target, the measured minimum and the estimate of each mode.
    ``size``: where the error was measured; ``timing_size``: where the frames were timed."""
    plt = _plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.5, 4.6), gridspec_kw={"wspace": 0.38})
    for curve in scene.curves:
        pts = curve.points
        style = _style(curve.label)
        left.plot([p.frame_ms for p in pts], [p.rmse for p in pts], label=curve.label, **style)
        right.plot([p.samples for p in pts], [p.rmse for p in pts], label=curve.label, **style)
        for extreme in (pts[0], pts[-1]):
            left.annotate(str(extreme.samples), (extreme.frame_ms, extreme.rmse), fontsize=6,
                          xytext=(3, 2), textcoords="offset points", color=style["color"])
        measured, estimate = curve.measured_min_samples, curve.estimated_samples
        if measured:
            right.plot([measured], [target], marker="o", markersize=7, markerfacecolor="none",
                       color=style["color"], linestyle="none")
        if estimate:
            right.axvline(estimate, color=style["color"], linestyle=":", linewidth=1.0, ymax=0.12)
    flat = {(c.label, p.samples): p for c in scene.curves for p in c.points}
    front = [flat[(f.label, f.samples)] for f in scene.pareto]
    left.step([p.frame_ms for p in front], [p.rmse for p in front], where="post", color="k",
              linewidth=2.5, alpha=0.25, label="Pareto front")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log(ax, "x")
        ax.axhline(target, color="grey", linewidth=0.8, linestyle="--")
        ax.grid(True, which="both", alpha=0.2)
        ax.set_ylabel("RMSE vs float64 reference (premultiplied RGBA)", fontsize=8)
    left.set_xlabel(f"frame time, ms ({timing_size[0]}x{timing_size[1]})", fontsize=8)
    right.set_xlabel("samples per pixel", fontsize=8)
    left.legend(fontsize=7)
    right.set_title(f"circles: measured fewest samples for RMSE {target:g}; dotted ticks at the bottom: "
                    "the estimate", fontsize=8)
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    psnr = left.secondary_yaxis("right", functions=(lambda e: -20 * np.log10(np.maximum(e, 1e-12)),
                                                    lambda p: 10 ** (-p / 20)))
    psnr.yaxis.set_major_locator(FixedLocator([10, 20, 30, 40, 50, 60, 70, 80]))
    psnr.yaxis.set_minor_locator(NullLocator())
    psnr.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0f}"))
    psnr.set_ylabel("PSNR, dB", fontsize=8)
    fig.suptitle(f"Accuracy against time: {scene.title} / {scene.tf} (error at {size[0]}x{size[1]})", fontsize=10)
    return _save(fig, path)


SWEEP_TITLES = {"width": ("TF sharpness", "peak half-width (fraction of the value range)"),
                "extinction": ("extinction", "opacity per unit length (voxel)"),
                "steps": ("step length", "samples per pixel")}


def stability(stab: Stability, path: Path) -> Path:
    plt = _plt()
    sweeps = stab.sweeps
    fig, axes = plt.subplots(1, len(sweeps), figsize=(5.4 * len(sweeps), 4.6), squeeze=False)
    target = stab.target_rmse
    color = {m.label: f"C{i}" for i, m in enumerate(stab.methods)}  # one colour per method
    for ax, (name, sw) in zip(axes[0], sweeps.items(), strict=True):
        params = sw.param
        for label, errors in sw.rmse.items():
            ax.plot(params, errors, marker="o", markersize=3, label=label, color=color.get(label),
                    linestyle="--" if "taylor" in label or "8-bit" in label or "256" in label else "-")
            for i in _breakdown_points(params, errors, sw.breakdown[label], target):
                ax.plot([params[i]], [errors[i]], marker="X", markersize=10, color=color.get(label),
                        markeredgecolor="k", linestyle="none")
        ax.set_xscale("log")
        ax.set_yscale("log")
        if name != "width":
            _plain_log(ax, "x")
        ax.axhline(target, color="grey", linestyle="--", linewidth=0.8)
        if name == "width":
            ax.set_xticks(params, [f"1/{round(1 / p)}" for p in params], fontsize=7)
            ax.xaxis.set_minor_formatter(_null())
            ax.invert_xaxis()  # harder to the right
        ax.set_title(f"{SWEEP_TITLES[name][0]} (X: breaks down, RMSE > {target:g})", fontsize=9)
        ax.set_xlabel(SWEEP_TITLES[name][1], fontsize=8)
        ax.set_ylabel("RMSE vs float64 reference", fontsize=8)
        ax.grid(True, which="both", alpha=0.2)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"Stability where methods fail ({stab.volume}, {stab.size[0]}x{stab.size[1]})",
                 fontsize=10)
    return _save(fig, path)


def _breakdown_points(params, errors, breakdown, target: float) -> list[int]:
    """Where to put the X: the first failing value of a one-sided sweep; for the step sweep the
    failing values next to the range that holds, at either end."""
    if not isinstance(breakdown, HoldsRange):
        return [] if breakdown.fails_at is None else [params.index(breakdown.fails_at)]
    lo, hi = breakdown.holds_from, breakdown.holds_to
    if lo is None:
        return []
    below = [i for i, p in enumerate(params) if p < lo and errors[i] > target]
    above = [i for i, p in enumerate(params) if p > hi and errors[i] > target]
    return ([max(below, key=lambda i: params[i])] if below else []) + \
           ([min(above, key=lambda i: params[i])] if above else [])


def sampling_estimate(points: list[EstimatePoint], path: Path) -> Path:
    """Estimated against measured minimum samples for the target, every scene and mode."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    values = [v for p in points for v in (p.measured, p.estimated)]
    lo, hi = min(values) / ESTIMATE_CLOSE, max(values) * ESTIMATE_CLOSE
    line = np.array([lo, hi])
    ax.plot(line, line, color="k", linewidth=1)
    ax.fill_between(line, line / ESTIMATE_CLOSE, line * ESTIMATE_CLOSE, color="grey", alpha=0.15,
                    label=f"within {ESTIMATE_CLOSE:g}x")
    for label in dict.fromkeys(p.label for p in points):
        style = {k: v for k, v in _style(label).items() if k not in ("linestyle", "linewidth")}
        for fitted in (True, False):
            sel = [p for p in points if p.label == label and p.fitted_on == fitted]
            if not sel:
                continue
            extra = {} if fitted else {"markerfacecolor": "none", "markersize": 7}
            ax.plot([p.measured for p in sel], [p.estimated for p in sel], linestyle="none",
                    label=label + ("" if fitted else " (not fitted on)"), **{**style, **extra})
        for p in [p for p in points if p.label == label]:
            ax.annotate(p.dataset, (p.measured, p.estimated), fontsize=6, xytext=(3, -6),
                        textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log(ax)
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("measured fewest samples per pixel for the target", fontsize=8)
    ax.set_ylabel("core.sampling.estimate_samples", fontsize=8)
    ax.grid(True, which="both", alpha=0.2)
    ax.legend(fontsize=7)
    ax.set_title("--samples auto: estimate against measurement", fontsize=10)
    return _save(fig, path)


def editing(edit: Editing, path: Path) -> Path:
    plt = _plt()
    rows = edit.rows
    fig, ax = plt.subplots(figsize=(6, 3.4))
    labels = [f"{r.table_size}\u00b2 table" for r in rows] + [f"integral functions ({r.table_size})" for r in rows]
    values = [r.table_over_frame for r in rows] + [r.approx_over_frame for r in rows]
    colors = ["#1f77b4"] * len(rows) + ["#2ca02c"] * len(rows)
    ax.barh(labels, values, color=colors)
    ax.axvline(1.0, color="k", linewidth=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("rebuild time / one frame", fontsize=8)
    for i, v in enumerate(values):
        ax.annotate(f"{v:.3g}", (v, i), fontsize=7, xytext=(3, -3), textcoords="offset points")
    ax.set_title(f"TF editing: table rebuild relative to a frame ({edit.title}, "
                 f"{edit.size[0]}x{edit.size[1]})", fontsize=9)
    return _save(fig, path)


def ceiling(ceil: Ceiling, path: Path) -> Path:
    plt = _plt()
    rows = ceil.measured
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    modes = list(rows[0].modes) if rows else []
    x = np.arange(len(rows))
    width = 0.8 / max(len(modes), 1)
    for i, m in enumerate(modes):
        ax.bar(x + (i - (len(modes) - 1) / 2) * width, [r.modes[m].fraction for r in rows], width,
               label=m, color=COLORS.get(m))
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xticks(x, [r.dataset for r in rows], fontsize=8)
    ax.set_ylabel("samples/s as a fraction of fetch-only", fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title("The ceiling: each classification against a shader that only fetches", fontsize=9)
    return _save(fig, path)


def peer(result: Peer, images: dict[str, np.ndarray], path: Path) -> Path:
    plt = _plt()
    reference = images["reference"]
    fig, axes = plt.subplots(2, len(images), figsize=(2.6 * len(images), 5.4), squeeze=False)
    diffs = {k: np.abs(np.asarray(v, float) - reference)[..., :3].max(axis=-1) for k, v in images.items()}
    vmax = max(0.05, max(float(d.max()) for d in diffs.values()))
    for i, (name, image) in enumerate(images.items()):
        axes[0][i].imshow(_rgb(image), interpolation="nearest")
        axes[0][i].set_title(name, fontsize=8)
        axes[1][i].imshow(diffs[name], cmap="magma", vmin=0, vmax=vmax, interpolation="nearest")
        axes[1][i].set_title("|difference| from reference" if name != "reference" else "", fontsize=7)
        for ax in (axes[0][i], axes[1][i]):
            ax.axis("off")
    fig.suptitle(f"VTK's GPU ray caster beside ours: {result.title}, {result.samples} samples per pixel",
                 fontsize=9)
    return _save(fig, path)


def shaded_accuracy(result: ShadingSection, path: Path) -> Path:
    """Shaded error against frame time, one line per classification, labelled with samples."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for classification, points in result.accuracy.items():
        style = _style(classification)
        ax.plot([p.frame_ms for p in points], [p.rmse for p in points], label=classification, **style)
        for p in points:
            ax.annotate(str(p.samples), (p.frame_ms, p.rmse), fontsize=6, xytext=(3, 2), textcoords="offset points",
                        color=style["color"])
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log(ax, "x")
    ax.grid(True, which="both", alpha=0.2)
    ax.set_xlabel(f"frame time, ms ({result.timing_size[0]}x{result.timing_size[1]})", fontsize=8)
    ax.set_ylabel(f"RMSE vs the shaded float64 reference ({result.accuracy_size[0]}x{result.accuracy_size[1]})",
                  fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title(f"Shaded ({result.accuracy_model}) accuracy against time: {result.accuracy_dataset}", fontsize=9)
    return _save(fig, path)


def _error_against_time(result: AdaptiveSteps | AdaptivePreint, labels: tuple[str, str], colors: tuple[str, str],
                        title: str, path: Path) -> Path:
    """Error against frame time per scene, the scene's curve off and on (``labels``, ``colors``),
    each point labelled with its samples."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(result.scenes), figsize=(3.6 * len(result.scenes), 3.4), squeeze=False)
    for ax, scene in zip(axes[0], result.scenes, strict=True):
        for on, label, color in zip((False, True), labels, colors, strict=True):
            points = scene.curve(on)
            ax.plot([p.frame_ms for p in points], [p.rmse for p in points], color=color, marker="s", markersize=4,
                    linewidth=1.4, label=label)
            for p in points:
                ax.annotate(str(p.samples), (p.frame_ms, p.rmse), fontsize=6, xytext=(3, 2),
                            textcoords="offset points", color=color)
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log(ax, "x")
        ax.grid(True, which="both", alpha=0.2)
        ax.set_title(f"{scene.title} ({scene.tf})", fontsize=8)
        ax.set_xlabel(f"frame time, ms ({result.timing_size[0]}x{result.timing_size[1]})", fontsize=7)
    axes[0][0].set_ylabel(f"RMSE vs the float64 reference ({result.size[0]}x{result.size[1]})", fontsize=7)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def adaptive_steps(result: AdaptiveSteps, path: Path) -> Path:
    """Pre-integration's error against frame time per scene, adaptive steps off and on."""
    return _error_against_time(result, ("adaptive steps off", "adaptive steps on"),
                               (COLORS["preint"], COLORS["preint-approx"]),
                               "Pre-integration with and without adaptive steps: error against time", path)


def adaptive_preint(result: AdaptivePreint, path: Path) -> Path:
    """Pre-integration's error against frame time per scene, linear and adaptive."""
    return _error_against_time(result, ("linear preint", "adaptive preint"), (COLORS["preint"], COLORS["post"]),
                               "Adaptive against linear pre-integration: error against time", path)


def cut_accuracy(result: CutsSection, path: Path) -> Path:
    """Error against samples, post and preint, uncut (solid) and with the tilted clip plane
    (dashed), each against the reference with the same cut."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 3.4))
    for classification in ("post", "preint"):
        for cut in (False, True):
            points = result.curve(classification, cut)
            ax.plot([p.samples for p in points], [p.rmse for p in points], color=COLORS[classification],
                    marker=MARKERS[classification], markersize=4, linewidth=1.4, linestyle="--" if cut else "-",
                    label=f"{classification}, {'clip plane' if cut else 'uncut'}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log(ax, "x")
    ax.grid(True, which="both", alpha=0.2)
    ax.set_xlabel("samples per pixel along the diagonal", fontsize=7)
    ax.set_ylabel(f"RMSE vs the float64 reference ({result.size[0]}x{result.size[1]})", fontsize=7)
    ax.legend(fontsize=7)
    ax.set_title(f"{result.title} ({result.tf}): a tilted cut against the uncut volume", fontsize=8)
    return _save(fig, path)


VERSUS_COLORS = {**COLORS, "VTK": "#7f7f7f", "ceiling (every fetch)": "#ff7f0e"}


def channel_costs(result: ChannelCost, path: Path, configurations: list[tuple[int, int]]) -> Path:
    """Each configuration's (channels, hidden) frame time as a ratio to the one-channel frame,
    per classification with skipping on (solid) and off (hatched), and its table reads per
    segment (counted) as a line."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.2, 3.4))
    modes = [(c, skipping) for c in sorted({f.classification for f in result.frames}) for skipping in (True, False)]
    width = 0.8 / len(modes)
    x = np.arange(len(configurations))
    for index, (classification, skipping) in enumerate(modes):
        frames = [result.frame(channels, hidden, classification, skipping) for channels, hidden in configurations]
        ax.bar(x + (index - (len(modes) - 1) / 2) * width, [f.ratio if f else np.nan for f in frames], width,
               color=COLORS.get(classification, "#555555"), alpha=1.0 if skipping else 0.45,
               hatch=None if skipping else "//", label=f"{classification}, skipping {'on' if skipping else 'off'}")
    reads = [result.frame(channels, hidden, modes[0][0], False) for channels, hidden in configurations]
    ax.plot(x, [f.table_reads / f.segments if f and f.segments else np.nan for f in reads], color="black",
            marker="o", markersize=4, linestyle="none", label="table reads per segment (counted)")
    ax.set_xticks(x, [f"{channels}" if hidden == 0 else f"{channels}, {hidden} hidden"
                      for channels, hidden in configurations], fontsize=7)
    ax.set_xlabel("channels of the volume", fontsize=7)
    ax.set_ylabel("frame time / one channel's", fontsize=7)
    ax.grid(True, axis="y", alpha=0.2)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title(f"The cost of each visible channel ({result.size[0]}x{result.size[1]}, {result.samples} samples)",
                 fontsize=9)
    return _save(fig, path)


def versus(result: Versus, path: Path) -> Path:
    """Frame time per scene: VTK (where it ran), our post and preint, and the fetch-only ceiling."""
    plt = _plt()
    rows = result.measured
    bars = {"VTK": [r.vtk_ms or 0.0 for r in rows]}
    for c in rows[0].frame_ms if rows else ():
        bars[c] = [r.frame_ms[c] for r in rows]
    bars["ceiling (every fetch)"] = [r.ceiling_ms for r in rows]
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    x = np.arange(len(rows))
    width = 0.8 / len(bars)
    for i, (name, values) in enumerate(bars.items()):
        ax.bar(x + (i - (len(bars) - 1) / 2) * width, values, width, label=name, color=VERSUS_COLORS.get(name))
    ax.set_xticks(x, [f"{r.dataset}\nskipping {'on' if r.skipping else 'off'}" for r in rows], fontsize=8)
    ax.set_ylabel(f"frame, ms ({result.size[0]}x{result.size[1]})", fontsize=8)
    ax.legend(fontsize=7)
    ax.set_title("VolRay against VTK's GPU ray caster and the fetch ceiling", fontsize=9)
    return _save(fig, path)


def _null():
    from matplotlib.ticker import NullFormatter

    return NullFormatter()


def fmt_ms(ms: float) -> str:
    return f"{ms:.0f}" if ms >= 100 else f"{ms:.1f}" if ms >= 10 else f"{ms:.2f}"


HEADLINE_COLORS = {"VTK": "#7f7f7f", "post": COLORS["post"], "preint": COLORS["preint"],
                   "adaptive preint": "#9467bd"}


def headline(result: Headline, path: Path) -> Path:
    """Error against frame time per scene: VTK and our three modes, each point labelled with its
    samples, and VTK's error at its headline sample count as a dotted line."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(result.scenes), figsize=(3.8 * len(result.scenes), 3.6), squeeze=False)
    for ax, scene in zip(axes[0], result.scenes, strict=True):
        for renderer, color in HEADLINE_COLORS.items():
            points = scene.curve(renderer)
            if not points:
                continue
            ax.plot([p.frame_ms for p in points], [p.rmse for p in points], color=color, marker="o", markersize=4,
                    linewidth=1.4, label=renderer)
            for p in points:
                ax.annotate(str(p.samples), (p.frame_ms, p.rmse), fontsize=6, xytext=(3, 2),
                            textcoords="offset points", color=color)
        if scene.vtk_quality is not None:
            ax.axhline(scene.vtk_quality, color=HEADLINE_COLORS["VTK"], linestyle=":", linewidth=1.0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log(ax, "x")
        ax.grid(True, which="both", alpha=0.2)
        ax.set_title(f"{scene.title} ({scene.tf})", fontsize=8)
        ax.set_xlabel(f"frame time, ms ({result.timing_size[0]}x{result.timing_size[1]})", fontsize=7)
    axes[0][0].set_ylabel(f"RMSE, premultiplied RGB ({result.size[0]}x{result.size[1]})", fontsize=7)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Error against frame time, VTK and VolRay (dotted: VTK's error at {result.vtk_samples} samples)",
                 fontsize=9)
    return _save(fig, path)
