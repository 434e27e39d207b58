"""Section 6: VTK's GPU ray caster on the same machine, scene and samples: error and frame time
(core/bench/peer_vtk.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .. import charts, peer_vtk, summary
from ..machine import caption
from ..page import chart_link, figure, not_measured, size_text, table
from ..results import Peer, Results, Section
from ..section import BenchSection


def _text(peer: Section, results: Results, charts_by_name: Mapping[str, str]) -> str:
    machine = results.machine
    out: list[str] = []
    if not isinstance(peer, Peer) or not peer.ok:
        out.append(not_measured(peer, "The VTK peer"))
        out.append("VTK is a benchmark extra: `pip install -r requirements-bench.txt`.\n")
        return "\n".join(out)
    out.append(f"VTK {peer.vtk_version} (`{peer.vtk_window}`, renderer {peer.vtk_renderer}), "
               f"`vtkGPUVolumeRayCastMapper` in a child process, on {peer.title}: the same camera, "
               f"sample distance {peer.sample_distance:.5g} box units ({peer.samples} samples along "
               f"the diagonal, 1 ray, no jitter), early termination at VTK's default, the same transfer "
               f"function as colour and scalar-opacity points with `ScalarOpacityUnitDistance` = our unit "
               f"(VTK's opacity correction 1 - (1 - a)^(d / unit) is our 1 - exp(-tau d)), voxels as "
               f"points at our cell centres plus one edge-replicated layer and six clipping planes on "
               f"our box (our clamp-to-edge reconstruction). Error at {size_text(peer.error_size)} against "
               f"the same float64 reference, frame time at {size_text(peer.timing_size)} (wall clock "
               f"around `Render()` + `WaitForCompletion()`, median of {peer.repeats} after warm-up). "
               f"VTK reads back an 8-bit framebuffer, which alone costs about 0.001 RMSE"
               f"{'' if peer.vtk_alpha_valid else '; its alpha channel did not match, so compare RGB'}.\n")
    rows = [[r.renderer, charts.fmt_ms(r.frame_ms), figure(r.rmse_rgb), figure(r.psnr_rgb), figure(r.rmse_rgba)]
            for r in peer.rows]
    out.append(table(["renderer", "frame, ms", "RMSE (premultiplied RGB)", "PSNR RGB, dB", "RMSE RGBA"], rows))
    out.append(caption(machine) + "\n")
    out.append(chart_link(charts_by_name, "peer", "VTK beside ours"))
    return "\n".join(out)


def _charts(peer: Section, folder: Path) -> dict[str, Path]:
    if not (isinstance(peer, Peer) and peer.ok and peer.images):
        return {}
    return {"peer": charts.peer(peer, peer.images, folder / "peer_vtk.png")}


SECTION = BenchSection(
    name="peer", number=6, title="A peer on the same machine: VTK's GPU ray caster",
    measure=lambda ctx, done: peer_vtk.run(ctx), text=_text, charts=_charts,
    chart_links={"peer": "VTK peer"}, summary=summary.peer_rows,
)
