"""Section 15: bricked out-of-core volumes: bricked against the single texture by camera
distance, a large memory-mapped raw and a simulated 1 TiB store (core/bench/bricks.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ...limits import describe_bytes
from ..bricks import CLOSE_SIZE, GPU_POOL, BricksSection, run
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Results, Section
from ..section import BenchSection

TARGET_RATIO = 1.2  # bricked over single-texture frame time, on a volume that fits


def _levels(levels: Mapping[int, int]) -> str:
    return ", ".join(f"L{level}: {count}" for level, count in sorted(levels.items()))


def _text(result: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    if not isinstance(result, BricksSection) or not result.ok:
        return not_measured(result, "The bricks section")
    dims = " x ".join(str(n) for n in result.fits_dims)
    out = [f"A {dims} uint16 volume that fits the GPU, rendered from the single texture and bricked "
           f"({result.settings}, {size_text(result.size)}, wall time of `Raycaster.render` with its readback, "
           f"median of {result.repeats} after a warm-up frame; bricked frames choose their bricks and write the "
           f"page table every frame). Bytes: what the frame samples from (the bricks it uses; the whole "
           f"texture).\n"]
    rows = [[f"{p.distance:g}", f"{p.single_ms:.1f}", f"{p.bricked_ms:.1f}", f"{p.plan_ms:.1f}",
             f"{p.bricked_ms / p.single_ms:.2f}",
             describe_bytes(p.single_bytes), describe_bytes(p.bricked_bytes), figure(p.rmse), _levels(p.levels)]
            for p in result.points]
    out.append(table(["distance", "single, ms", "bricked, ms", "of it the plan, ms", "bricked / single", "single bytes",
                      "bricked bytes", "RMSE vs single", "bricks by level"], rows))
    worst = max(p.bricked_ms / p.single_ms for p in result.points)
    verdict = "meets" if worst <= TARGET_RATIO else "misses"
    out.append(f"The bricked path costs at most {worst:.2f}x the single texture here: it {verdict} the "
               f"{TARGET_RATIO}x target. Far away it samples coarser levels (fewer bytes, an RMSE the level "
               f"choice allows: voxels of at most one pixel or one step).\n")
    out.append(chart_link(charts_by_name, "bricks", "frame time and bytes against camera distance"))
    if result.large:
        out.append(f"\nLarge volumes, GPU budget {describe_bytes(GPU_POOL)}, {size_text(result.size)}: first image "
                   "(cold: the pyramid's one-time build included; warm: a new ray caster, the pyramid from its "
                   "cache folder), the process's resident memory after the run (RSS; anonymous: what the memory "
                   "maps' pages, which the kernel may drop, do not account for) and the voxels loaded per "
                   "covered pixel, far (the whole volume in view) and close (inside the material, looking in, "
                   f"{size_text(CLOSE_SIZE)}, a step of one level-0 voxel: level 0 wherever a voxel is a pixel "
                   "or more on screen).\n")
        rows = [[v.label, " x ".join(map(str, v.dims)), "n/a" if v.build_s is None else f"{v.build_s:.1f}",
                 f"{v.first_cold_s:.1f}", "n/a" if v.first_warm_s is None else f"{v.first_warm_s:.1f}",
                 describe_bytes(v.rss_bytes), describe_bytes(v.anon_bytes), f"{v.far_voxels_per_pixel:.0f}",
                 f"{v.close_voxels_per_pixel:.0f}",
                 _levels(v.close_levels) + (" (pool full: coarser)" if v.close_coarsened else "")]
                for v in result.large]
        out.append(table(["volume", "dims", "pyramid build, s", "first image cold, s", "first image warm, s",
                          "RSS", "anonymous", "voxels / pixel far", "voxels / pixel close", "close-up bricks"],
                         rows))
        built = [v for v in result.large if v.build_s is not None]
        computed = [v for v in result.large if v.build_s is None]
        firsts = []
        if built:
            firsts.append(f"at most {max(v.first_cold_s for v in built):.1f} s for a raw whose pyramid is built first, "
                          f"{max(v.first_warm_s for v in built):.1f} s once it is cached")
        if computed:
            firsts.append(f"{max(v.first_cold_s for v in computed):.1f} s for the store, which needs no build")
        out.append(f"First images took {'; '.join(firsts)}. On a software renderer the GPU "
                   f"pool is host memory too: the anonymous figure includes it (up to {describe_bytes(GPU_POOL)}). "
                   "A store read lazily (OME-Zarr, the simulated one) knows a brick's value range only once it is "
                   "read, so its frames also load bricks the transfer function leaves empty, which a pyramid built "
                   "here skips from its first frame on.")
        if len(result.large) > 1:
            first, last = max(result.large[:-1], key=lambda v: v.nbytes), result.large[-1]
            out.append(f"Voxels per pixel, {last.label} over {first.label}: far "
                       f"{last.far_voxels_per_pixel / first.far_voxels_per_pixel:.1f}x, close "
                       f"{last.close_voxels_per_pixel / first.close_voxels_per_pixel:.1f}x, for "
                       f"{last.nbytes / first.nbytes:.0f}x the data.\n")
    out.append(caption(results.machine) + "\n")
    return "\n".join(out)


def _charts(result: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(result, BricksSection) and result.ok and result.points):
        return {}
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    distance = [p.distance for p in result.points]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    left.plot(distance, [p.single_ms for p in result.points], "o-", label="single texture")
    left.plot(distance, [p.bricked_ms for p in result.points], "s-", label="bricked")
    left.set(xlabel="camera distance (x default framing)", ylabel="frame, ms", xscale="log")
    right.plot(distance, [p.single_bytes / 2 ** 20 for p in result.points], "o-", label="single texture")
    right.plot(distance, [p.bricked_bytes / 2 ** 20 for p in result.points], "s-", label="bricked")
    right.set(xlabel="camera distance (x default framing)", ylabel="bytes sampled from, MiB", xscale="log",
              yscale="log")
    for ax in (left, right):
        ax.set_xticks(distance, [f"{d:g}" for d in distance])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = folder / "bricks.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {"bricks": path}


SECTION = BenchSection(
    name="bricks", number=15, title="Bricked out-of-core volumes: the cost follows the screen",
    measure=lambda ctx, done: run(ctx), text=_text, charts=_charts, chart_links={"bricks": "bricks"},
)
