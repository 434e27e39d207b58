"""`python -m core render | info`: the command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys

import numpy as np

from .camera import Camera, default_camera
from .errors import VolRayError
from .io import open_volume
from .settings import CLASSIFICATIONS, COMPOSITINGS, OPACITIES, RenderSettings
from .transfer import TransferFunction, default_transfer_function

DEFAULT_VOLUME = "builtin:marschner-lobb"


def _add_volume_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dims", nargs=3, type=int, metavar=("W", "H", "D"),
                   help="voxel dims of a raw file (or resolution of a built-in volume)")
    p.add_argument("--dtype", choices=["uint8", "uint16", "float32", "int8", "int16", "float64"],
                   help="voxel type of a raw file (default uint8)")
    p.add_argument("--byte-order", choices=["little", "big"], help="byte order of a raw file")
    p.add_argument("--spacing", nargs=3, type=float, metavar=("SX", "SY", "SZ"), help="voxel spacing")
    p.add_argument("--window", nargs=2, type=float, metavar=("LO", "HI"),
                   help="data values mapped to s = 0 and 1")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m core", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    d = RenderSettings()

    r = sub.add_parser("render", help="ray-cast a volume to an image")
    r.add_argument("--volume", default=DEFAULT_VOLUME, help="PATH or builtin:NAME (default %(default)s)")
    _add_volume_arguments(r)
    r.add_argument("--tf", help="transfer function JSON (default: a built-in one)")
    r.add_argument("--camera", help="camera JSON (default: a three-quarter view of the box)")
    r.add_argument("--size", nargs=2, type=int, default=(512, 512), metavar=("W", "H"))
    r.add_argument("--classification", choices=CLASSIFICATIONS, default=d.classification)
    r.add_argument("--compositing", choices=COMPOSITINGS, default=d.compositing)
    r.add_argument("--opacity", choices=OPACITIES, default=d.opacity,
                   help="1 - exp(-tau d) or its Taylor form tau d")
    r.add_argument("--rays", type=int, default=d.rays, help="rays per pixel")
    r.add_argument("--samples", type=_samples_arg, default=d.samples,
                   help="samples per pixel along the box diagonal, shared by the rays; 'auto': the "
                        "fewest expected to reach RMSE 1e-2 (core.sampling.estimate_samples)")
    r.add_argument("--jitter", action=argparse.BooleanOptionalAction, default=d.jitter,
                   help="shift the rays inside the pixel (anti-aliasing) and dither their starts")
    r.add_argument("--coherence", action=argparse.BooleanOptionalAction, default=d.coherence,
                   help="start rays 2..R where ray 1 met the first non-empty sample")
    r.add_argument("--empty-skipping", action=argparse.BooleanOptionalAction, default=d.empty_skipping,
                   help="jump over bricks the transfer function makes invisible (exact)")
    r.add_argument("--termination", type=float, default=d.termination,
                   help="early ray termination opacity (1 disables)")
    r.add_argument("--table-size", type=int, default=d.table_size, help="transfer function table entries")
    r.add_argument("--repeat", type=int, default=0, metavar="N",
                   help="render N more times and print the median frame time as frame_ms=<value>")
    r.add_argument("--out", default="volray.png", help=".png, .exr or .npy (default %(default)s)")

    b = sub.add_parser("bench", help="run the benchmarks and write docs/BENCHMARKS.md, charts and JSON")
    b.add_argument("--quick", action="store_true", help="a run of a few minutes (fewer datasets and sizes)")
    b.add_argument("--out-dir", help="where BENCHMARKS.md and bench/ go (default: the repository's docs/)")
    b.add_argument("--paper-size", action="store_true",
                   help="time every frame at the paper's 512x512 with more repeats (for a real GPU)")
    b.add_argument("--no-peer", action="store_true", help="skip the VTK comparison")
    b.add_argument("--sections", help="comma-separated subset: table1,accuracy,peer,stability,sampling,editing,ceiling")
    b.add_argument("--no-progress", action="store_true", help="no progress bars")
    b.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)  # the test suite's minimal run

    i = sub.add_parser("info", help="print what a volume file holds")
    i.add_argument("path")
    _add_volume_arguments(i)
    i.add_argument("--json", action="store_true", help="machine-readable output")
    return parser


def _samples_arg(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") from None


def _hints(args: argparse.Namespace) -> dict:
    return {"dims": args.dims, "dtype": args.dtype, "byte_order": args.byte_order,
            "spacing": tuple(args.spacing) if args.spacing else None,
            "window": tuple(args.window) if args.window else None}


def load_volume(path: str, hints: dict):
    volume = open_volume(path, **{k: v for k, v in hints.items() if v is not None})
    overrides = {k: hints[k] for k in ("spacing", "window") if hints.get(k) is not None}
    # hints override what the file states
    return dataclasses.replace(volume, **overrides) if overrides else volume


def cmd_render(args: argparse.Namespace) -> int:
    from .gpu import Raycaster
    from .output import write_image

    if args.repeat < 0:
        raise VolRayError(f"--repeat must be >= 0, got {args.repeat}")
    volume = load_volume(args.volume, _hints(args))
    tf = TransferFunction.load(args.tf) if args.tf else default_transfer_function()
    camera = Camera.load(args.camera) if args.camera else default_camera(volume.extent)
    settings = RenderSettings(classification=args.classification, compositing=args.compositing,
                              rays=args.rays, samples=RenderSettings.samples if args.samples == "auto"
                              else args.samples, jitter=args.jitter,
                              coherence=args.coherence, opacity=args.opacity,
                              termination=args.termination, table_size=args.table_size,
                              empty_skipping=args.empty_skipping)
    if args.samples == "auto":
        from .sampling import estimate_samples

        settings = settings.replace(samples=estimate_samples(volume, tf, settings))
        print(f"--samples auto: {settings.samples} samples per pixel (core.sampling.estimate_samples)")
    with Raycaster() as raycaster:
        image = raycaster.render(volume, tf, camera, tuple(args.size), settings)
        times = []
        for _ in range(args.repeat):
            image = raycaster.render(volume, tf, camera, tuple(args.size), settings)
            times.append(raycaster.last_frame_ms)
        if not np.isfinite(image).all():
            raise VolRayError("the renderer produced non-finite pixels (please report this)")
        out = write_image(args.out, image)
        print(f"wrote {out} ({args.size[0]}x{args.size[1]}, {settings.classification}, "
              f"{settings.compositing}, {settings.rays} rays x {settings.samples} samples) "
              f"on {raycaster.renderer_name}")
        if times:
            print(f"timing: {raycaster.timing_method}, median of {len(times)} after a warm-up")
            print(f"frame_ms={statistics.median(times):.3f}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    volume = load_volume(args.path, _hints(args))
    lo, hi = volume.value_range()
    info = {"dims": list(volume.dims), "dtype": str(volume.data.dtype.newbyteorder("=").name),
            "spacing": list(volume.spacing), "range": [lo, hi], "window": list(volume.window),
            "extent": [round(float(v), 6) for v in volume.extent],
            "metadata": {k: v for k, v in volume.metadata.items() if isinstance(v, (str, int, float))}}
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{args.path}\n  dims     {' '.join(map(str, info['dims']))} (W H D)\n"
              f"  dtype    {info['dtype']}\n  spacing  {' '.join(f'{v:g}' for v in info['spacing'])}\n"
              f"  range    {lo:g} .. {hi:g}\n  window   {info['window'][0]:g} .. {info['window'][1]:g}")
        for k, v in info["metadata"].items():
            print(f"  {k:<8} {v}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import time

    from . import bench

    start = time.perf_counter()
    command = "python -m core " + " ".join(sys.argv[1:] if sys.argv[1:2] == ["bench"] else ["bench"])
    results = bench.run(quick=args.quick, out_dir=args.out_dir or bench.DEFAULT_OUT,
                        level="smoke" if args.smoke else None, paper_size=args.paper_size,
                        peer=not args.no_peer, progress=not args.no_progress, command=command,
                        sections=tuple(s for s in args.sections.split(",") if s) if args.sections else None)
    out = args.out_dir or bench.DEFAULT_OUT
    print(f"wrote {out}/BENCHMARKS.md, {out}/bench/ in {time.perf_counter() - start:.0f} s")
    for name in results.errors:
        print(f"error: section {name} failed (see above and the report's notes)", file=sys.stderr)
    return 1 if results.errors else 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return {"render": cmd_render, "info": cmd_info, "bench": cmd_bench}[args.command](args)
    except VolRayError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
