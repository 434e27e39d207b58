"""Section 15: bricked out-of-core volumes: bricked against the single texture by camera
distance, a large memory-mapped raw and a simulated 1 TiB store (core/bench/bricks.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ...limits import describe_bytes
from ..bricks import CLOSE_SIZE, CROP_HALF, GPU_POOL, PROGRESSIVE_S, BricksSection, run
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
                   f"(cold: nothing of the pyramid built, a progressive pool that builds bricks from voxels already there, "
                   f"the finest first, for {PROGRESSIVE_S:g} s and previews the rest by strided reads of the data; warm: a new ray "
                   "caster, the pyramid's built part from its cache folder), the far view's final frame right after "
                   "the cold one (every brick it needs built, the coarse ones from the data), the process's resident "
                   "memory after the run (RSS; anonymous: what the memory maps' pages, which the kernel may drop, do "
                   "not account for), the voxels loaded per covered pixel, far (the whole volume in view) and close "
                   f"(inside the material, looking in, {size_text(CLOSE_SIZE)}, a step of one level-0 voxel: level 0 "
                   "wherever a voxel is a pixel or more on screen), and the close-up crop check: a camera just "
                   f"before a face looking down a column of {2 * CROP_HALF} x {2 * CROP_HALF} level-0 voxels, the "
                   "bricked final frame against the single texture of the column's voxels.\n")
        rows = [[v.label, " x ".join(map(str, v.dims)),
                 f"{v.first_cold_s:.1f}" + (f" ({v.first_previews} previews)" if v.first_previews else ""),
                 "n/a" if v.first_warm_s is None else f"{v.first_warm_s:.1f}"
                 + (f" ({v.warm_previews} previews)" if v.warm_previews else ""),
                 "n/a" if v.build_s is None else f"{v.build_s:.1f}",
                 describe_bytes(v.rss_bytes), describe_bytes(v.anon_bytes), f"{v.far_voxels_per_pixel:.0f}",
                 f"{v.close_voxels_per_pixel:.0f}",
                 _levels(v.close_levels) + (" (pool full: coarser)" if v.close_coarsened else ""),
                 "n/a" if v.crop_rmse is None else f"{figure(v.crop_rmse)} ({_levels(v.crop_levels)})"]
                for v in result.large]
        out.append(table(["volume", "dims", "first image cold, s", "first image warm, s", "far final frame, s",
                          "RSS", "anonymous", "voxels / pixel far", "voxels / pixel close", "close-up bricks",
                          "crop RMSE (its bricks)"], rows))
        built = [v for v in result.large if v.build_s is not None]
        computed = [v for v in result.large if v.build_s is None]
        firsts = []
        if built:
            firsts.append(f"at most {max(v.first_cold_s for v in built):.1f} s for a raw with nothing built, "
                          f"{max(v.first_warm_s for v in built):.1f} s from its cache (the far view's final frame: "
                          f"at most {max(v.build_s for v in built):.1f} s, once)")
        if computed:
            firsts.append(f"{max(v.first_cold_s for v in computed):.1f} s for the store, which needs no build")
        crops = [v.crop_rmse for v in result.large if v.crop_rmse is not None]
        out.append(f"First images took {'; '.join(firsts)}."
                   + (f" The close-up crops match the single texture of their voxels within RMSE {max(crops):.2g} "
                      "(the done-when: 0.01)." if crops else "")
                   + f" On a software renderer the GPU pool is host memory too: the anonymous figure includes it (up "
                   f"to {describe_bytes(GPU_POOL)}). A store read lazily (OME-Zarr, the simulated one, a raw's lazy "
                   "pyramid) knows a brick's value range only once it is read, so its first frames also load bricks "
                   "the transfer function leaves empty.")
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
