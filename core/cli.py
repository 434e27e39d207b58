"""`python -m core render | info`: the command line."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import re
import statistics
import sys
import warnings
from pathlib import Path
from typing import NoReturn

import numpy as np

from .camera import Camera, default_camera
from .channels import BLENDS, MAX_WEIGHT, ChannelStyle, first_look_styles
from .cuts import CAPS, MAX_CLIP_PLANES, MAX_CROPS, MAX_CUTAWAYS, ClipPlane, CutBox, Cuts
from .errors import SettingsError, VolRayError, VolRayWarning
from .framing import framing_camera
from .histogram import first_look, text_histogram
from .io import open_volume
from .labels import MODES as LABEL_MODES
from .labels import load_label_colors, table_of
from .lighting import Light, load_lights
from .limits import BUDGET_ENV, parse_bytes, set_memory_budget
from .request import RenderRequest, make_label_request, make_request
from .scene import (
    MAX_SCENE_VOLUMES,
    PlacedVolume,
    SceneRequest,
    camera_in,
    make_scene_request,
    placement,
    scene_frame,
)
from .series import is_series_source, open_series, time_of, volume_at
from .settings import AUTO, SETTINGS, RenderSettings
from .transfer import TransferFunction, default_transfer_function
from .volume import Volume, stack_channels

DEFAULT_VOLUME = "builtin:marschner-lobb"
HEADLIGHT = "headlight"
NEGATIVE_NUMBER = re.compile(r"^-(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)([eE][-+]?\d+)?$|^-inf(inity)?$", re.IGNORECASE)


def _add_volume_arguments(p: argparse.ArgumentParser) -> None:
    from .io.raw import BYTE_ORDERS, DEFAULT_DTYPE, DTYPES

    p.add_argument("--dims", nargs=3, type=int, metavar=("W", "H", "D"),
                   help="voxel dims of a raw file (or resolution of a built-in volume)")
    p.add_argument("--dtype", choices=DTYPES,
                   help=f"voxel type of a raw file (default {DEFAULT_DTYPE})")
    p.add_argument("--byte-order", choices=BYTE_ORDERS, help="byte order of a raw file")
    p.add_argument("--header-bytes", type=int, metavar="N",
                   help="bytes before the voxels of a raw file (a header VolRay cannot read)")
    p.add_argument("--channels", type=int, metavar="C",
                   help="values a voxel of a raw file, interleaved: a volume of C channels (default 1)")
    p.add_argument("--spacing", nargs=3, type=float, metavar=("SX", "SY", "SZ"), help="voxel spacing")
    p.add_argument("--window", nargs=2, type=float, metavar=("LO", "HI"),
                   help="data values mapped to s = 0 and 1")
    p.add_argument("--allow-external-data", action="store_true", default=None,
                   help="let a header name a data file outside its own folder (absolute, '..', "
                        "'~', a symlink out) or count its offset from the end of the file")


class ArgumentParser(argparse.ArgumentParser):
    """argparse, with its errors as one line and every number a value."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # argparse (3.13.0 here) takes '-1e3' for an option, though '-1000' is a value; no
        # option here looks like a number, so every number is a value (argparse has no public
        # hook for this: its own matcher is replaced)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="python -m core", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="ray-cast a volume to an image")
    r.add_argument("--volume", help=f"PATH or builtin:NAME (default {DEFAULT_VOLUME}; with --labels: none, "
                                    "the label map alone); repeat it for several volumes in one frame, the "
                                    f"options after each one ({', '.join(PLACED_OPTIONS)}) applying to it "
                                    f"(at most {MAX_SCENE_VOLUMES})")
    _add_place_argument(r)
    r.add_argument("--time", type=float, metavar="T",
                   help="render --volume as a time series (a 4D file, a numbered file, a folder or pattern "
                        "of volume files) at step T; a fraction blends two steps (2.5: half way from 2 to 3)")
    _add_volume_arguments(r)
    r.add_argument("--tf", action="append",
                   help="transfer function JSON (default: a first look at the data's histogram, "
                        "core.histogram.first_look; the default volume: the built-in one); repeat it "
                        "once per channel of a multi-channel volume, in channel order (one: every channel's)")
    r.add_argument("--add-channel", action="append", metavar="PATH",
                   help="a volume file on the same grid as --volume, added as its next channel(s); repeatable")
    r.add_argument("--channel-window", nargs=3, action="append", type=float, metavar=("C", "LO", "HI"),
                   help="the value window of channel C (1 = the first) of a multi-channel volume; "
                        "repeat it for each channel (default: --window, else the channel's first look)")
    _add_channel_style_arguments(r)
    r.add_argument("--labels", metavar="FILE",
                   help="an integer label map (on --volume's grid where --volume is given): each label "
                        "rendered in its colour (core/labels.py)")
    r.add_argument("--label-colors", metavar="FILE.json",
                   help='the label table of --labels: {"1": [r, g, b, a], ...} (default: the file\'s '
                        "segment colours, else one colour a label)")
    r.add_argument("--label-mode", choices=LABEL_MODES, default="labels",
                   help="labels: the labels' colours (over --volume where given); mask: --volume only inside "
                        "the labels; tint: --volume coloured by its label (default %(default)s)")
    r.add_argument("--camera", help="camera JSON (default: a three-quarter view of the box, framed on what "
                                    "the first look shows where it chose the transfer function)")
    r.add_argument("--light", default=HEADLIGHT, metavar=f"{HEADLIGHT}|FILE.json",
                   help="the lights of --shading phong|gooch: a light at the eye, or a JSON file "
                        "(docs/LIGHTING.md) of at most 4 lights in box space, scene space with --place "
                        "(default %(default)s)")
    r.add_argument("--size", nargs=2, type=int, default=(512, 512), metavar=("W", "H"))
    add_setting_arguments(r)
    _add_cut_arguments(r)
    r.add_argument("--repeat", type=int, default=0, metavar="N",
                   help="render N more times and print the median frame time as frame_ms=<value>")
    r.add_argument("--no-downsample", dest="downsample", action="store_false", default=None,
                   help="refuse a volume too big for the GPU instead of rendering a reduced level of detail")
    _add_budget_argument(r)
    _add_brick_arguments(r)
    r.add_argument("--out", default="volray.png", help=".png, .exr or .npy (default %(default)s)")
    r.add_argument("--error-out", metavar="FILE",
                   help="also write adaptive pre-integration's per-pixel error indicator (its split segments' "
                        "change, accumulated along the rays): .npy as (H, W) floats, .exr or .png as grey")

    if importlib.util.find_spec(f"{__package__}.bench") is not None:  # the extension's zip leaves it out
        from .bench import add_subcommand

        add_subcommand(sub)

    i = sub.add_parser("info", help="print what a volume file holds")
    i.add_argument("path")
    _add_volume_arguments(i)
    _add_budget_argument(i)
    i.add_argument("--json", action="store_true", help="machine-readable output")
    i.add_argument("--range", action="store_true",
                   help="also read the voxels for their value range and a text histogram")
    i.add_argument("--series", action="store_true",
                   help="list PATH's time steps (a 4D file, a numbered file; a folder or pattern of volume "
                        "files always is one): each one's file, dims and type (--range: value range)")
    return parser


# how a channel of a multi-channel volume is styled beyond its --tf and --channel-window
CHANNEL_STYLE_OPTIONS = ("--channel-blend", "--channel-weight", "--hide-channel")


def _add_channel_style_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--channel-blend", nargs=2, action="append", metavar=("C", "BLEND"),
                        help=f"how channel C mixes with the others: {', '.join(BLENDS)} (default media: "
                             "extinctions add; additive: it emits without absorbing, as fluorescence "
                             "channels compose; mip: its own maximum projection added over the rest)")
    parser.add_argument("--channel-weight", nargs=2, action="append", type=float, metavar=("C", "W"),
                        help=f"channel C's weight, 0..{MAX_WEIGHT:g}: it scales its extinction (its emission "
                             "where additive, its projection where mip); default 1")
    parser.add_argument("--hide-channel", action="append", type=float, metavar="C",
                        help="leave channel C out of the frame (it costs nothing per sample); repeatable")


# the options that a second and later --volume takes for itself (the first takes them among the rest)
PLACED_OPTIONS = ("--place", "--tf", "--window", "--channel-window", *CHANNEL_STYLE_OPTIONS, "--crop", "--clip-plane", "--dims",
                  "--dtype", "--byte-order", "--header-bytes", "--channels", "--spacing", "--allow-external-data")


def _add_place_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--place", nargs=6, type=float, metavar=("X", "Y", "Z", "SX", "SY", "SZ"),
                        help="where the --volume before it lies in a frame of several: its box's corner and size, "
                             "scene units (default: corner 0 0 0, the box's own size, longest side 1)")


def placed_parser() -> argparse.ArgumentParser:
    """The options of a second or later --volume (PLACED_OPTIONS): what applies to that volume."""
    parser = ArgumentParser(prog="python -m core render --volume", add_help=False)
    parser.add_argument("--volume", required=True)
    _add_volume_arguments(parser)
    _add_place_argument(parser)
    parser.add_argument("--tf", action="append")
    parser.add_argument("--channel-window", nargs=3, action="append", type=float, metavar=("C", "LO", "HI"))
    _add_channel_style_arguments(parser)
    _add_cut_arguments(parser)
    return parser


def split_volumes(argv: list[str]) -> tuple[list[str], list[argparse.Namespace]]:
    """(the command line less the second and later --volume groups, each group's own options):
    a group runs from its --volume to the next; what the group's parser does not know (--size,
    --samples ...) goes back to the command line, so frame options may stand anywhere."""
    if not argv or argv[0] != "render":
        return argv, []
    starts = [i for i, token in enumerate(argv) if token == "--volume" or token.startswith("--volume=")]
    if len(starts) < 2:
        return argv, []
    rest, groups = argv[:starts[1]], []
    for start, end in zip(starts[1:], [*starts[2:], len(argv)], strict=True):
        own, others = placed_parser().parse_known_args(argv[start:end])
        groups.append(own)
        rest += others
    return rest, groups


# each cut option: its dest, the most times it may be given and what its numbers are
CUT_OPTIONS = {"--crop": ("crop", MAX_CROPS, "corners"), "--clip-plane": ("clip_plane", MAX_CLIP_PLANES, "plane"),
               "--cutaway": ("cutaway", MAX_CUTAWAYS, "corners")}


def _add_cut_arguments(parser: argparse.ArgumentParser) -> None:
    """The cuts, in box space (the cameras' space: the box spans [0, extent], longest side 1)."""
    corners = ("X0", "Y0", "Z0", "X1", "Y1", "Z1")
    parser.add_argument("--crop", nargs=6, type=float, action="append", metavar=corners,
                        help="keep only the box between these corners, fractions 0..1 of each axis "
                             f"(repeatable, at most {MAX_CROPS}: their intersection)")
    parser.add_argument("--clip-plane", nargs=6, type=float, action="append",
                        metavar=("PX", "PY", "PZ", "NX", "NY", "NZ"),
                        help="keep the side of the plane through point P (box units) that normal N points "
                             f"to (repeatable, at most {MAX_CLIP_PLANES}; two facing planes keep a slab)")
    parser.add_argument("--cutaway", nargs=6, type=float, action="append", metavar=corners,
                        help="remove the box between these corners, fractions 0..1 of each axis "
                             f"(repeatable, at most {MAX_CUTAWAYS})")
    parser.add_argument("--cap", choices=CAPS, default="none",
                        help="what every cut face shows in ftb and btf: nothing (hollow), the transfer "
                             "function's colour there (opaque where it is not clear) or the value as an opaque "
                             "grey slice (default %(default)s)")


def cuts_from_arguments(args: argparse.Namespace, extent) -> Cuts:
    """The cuts of --crop, --clip-plane, --cutaway and --cap for a volume of ``extent``; a
    malformed or surplus cut is a SettingsError naming its option."""
    made: dict[str, list] = {}
    for option, (dest, most, kind) in CUT_OPTIONS.items():
        given = getattr(args, dest, None) or []
        if len(given) > most:
            raise SettingsError(f"{option} given {len(given)} times; at most {most}")
        made[dest] = []
        for numbers in given:
            try:
                if kind == "plane":
                    made[dest].append(ClipPlane(tuple(numbers[:3]), tuple(numbers[3:]), args.cap))
                else:
                    made[dest].append(CutBox.from_fractions(numbers[:3], numbers[3:], extent, args.cap))
            except SettingsError as e:
                raise SettingsError(f"{option} {' '.join(f'{v:g}' for v in numbers)}: {e}") from None
    return Cuts(tuple(made["clip_plane"]), tuple(made["crop"]), tuple(made["cutaway"]))


def describe_cuts(cuts: Cuts) -> str:
    """The cuts in force in a few words ("" for none)."""
    counts = [(len(cuts.planes), "clip plane"), (len(cuts.crops), "crop"), (len(cuts.cutaways), "cutaway")]
    return ", ".join(f"{n} {what}{'s' if n > 1 else ''}" for n, what in counts if n)


def add_setting_arguments(parser: argparse.ArgumentParser) -> None:
    """One option per render setting, from core.settings.SETTINGS: --name-with-dashes;
    --x/--no-x for switches, ``auto`` for settings that take None, N numbers for a vector, a
    name for an object reference, a repeatable option for a list; defaults are the schema's."""
    for name, spec in SETTINGS.items():
        flag = "--" + name.replace("_", "-")
        help_text = spec.help + (f", {spec.minimum:g} to {spec.maximum:g}" if spec.maximum is not None else "")
        help_text += f"; {AUTO}: {spec.auto}" if spec.auto else ""
        help_text += "; repeat the option for each item" if spec.kind == "list" else ""
        help_text += f" (default {_default_text(spec.default)})".replace("%", "%%")
        if spec.kind == "bool":
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=spec.default, help=help_text)
        elif spec.kind == "enum":
            parser.add_argument(flag, choices=spec.values, default=spec.default, help=help_text)
        elif spec.kind == "object":
            parser.add_argument(flag, default=spec.default, metavar=spec.metavar or "NAME", help=help_text)
        elif spec.kind in ("vector", "list"):
            # a list keeps argparse's default of None: its items are appended to a fresh list
            parser.add_argument(flag, nargs=spec.size if spec.kind == "vector" or spec.size > 1 else None,
                                type=_number_type(spec.number_type, auto=False),
                                action="append" if spec.kind == "list" else "store",
                                default=spec.default if spec.kind == "vector" else None,
                                metavar=spec.metavar, help=help_text)
        else:
            metavar = f"{spec.metavar}|{AUTO}" if spec.auto else spec.metavar
            parser.add_argument(flag, type=_number_type(spec.number_type, auto=spec.optional), default=spec.default,
                                metavar=metavar, help=help_text)


def _default_text(default: object) -> str:
    if default is None:
        return AUTO
    if isinstance(default, tuple):
        return " ".join(map(str, default)) if default else "none"
    return str(default)


def settings_from_arguments(args: argparse.Namespace) -> RenderSettings:
    """RenderSettings from the options add_setting_arguments made (``auto`` is None; a list
    option not given is the schema's default)."""
    values = {name: getattr(args, name) for name in SETTINGS}
    for name, spec in SETTINGS.items():
        if spec.kind == "list" and values[name] is None:
            values[name] = spec.default
    return RenderSettings(**values)


def _number_type(kind: type, auto: bool):
    def convert(text: str):
        if auto and text == AUTO:
            return None
        try:
            return kind(text)
        except ValueError:
            expected = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(
                f"expected {expected}{f' or {AUTO!r}' if auto else ''}, got {text!r}") from None

    convert.__name__ = kind.__name__  # argparse names the type in its messages
    return convert


def _add_budget_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--memory-budget", metavar="BYTES",
                        help=f"bytes one volume may claim, such as 2G or 512M (default: ${BUDGET_ENV}, "
                             "else half the memory available)")


def _add_brick_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bricked", action="store_true", default=None,
                        help="a volume beyond the GPU budget renders through a brick pool at the detail the view "
                             "needs (core/bricks.py) instead of downsampled whole; OME-Zarr always does")
    parser.add_argument("--gpu-budget", metavar="SIZE",
                        help="GPU memory for the volume's textures or brick pool, such as 1G or 512M (implies --bricked)")
    parser.add_argument("--host-budget", metavar="SIZE",
                        help="host memory for each volume's cached bricks, such as 2G (implies --bricked)")
    parser.add_argument("--full-resolution", action="store_true", default=None,
                        help="bricked frames load level 0 wherever the view sees the volume (implies --bricked)")


def _brick_options(args: argparse.Namespace) -> dict:
    """The Raycaster options of the brick arguments (none where none is given); --host-budget
    is set for the process (core.bricks.set_host_budget)."""
    from .bricks import set_host_budget

    options: dict = {}
    if args.gpu_budget is not None:
        options["gpu_memory_budget"] = parse_bytes(args.gpu_budget, "--gpu-budget")
    if args.host_budget is not None:
        set_host_budget(parse_bytes(args.host_budget, "--host-budget"))
    if args.full_resolution:
        options["full_resolution"] = True
    if options or args.bricked or args.host_budget is not None:
        options["bricked"] = True
    return options


def _hints(args: argparse.Namespace) -> dict:
    return {"dims": args.dims, "dtype": args.dtype, "byte_order": args.byte_order,
            "spacing": tuple(args.spacing) if args.spacing else None,
            "window": tuple(args.window) if args.window else None,
            "allow_external_data": args.allow_external_data, "header_bytes": args.header_bytes,
            "channels": args.channels}


def load_volume(path: str, hints: dict) -> Volume:
    """The volume at ``path``; hints (None: not given) describe raw data or override the file."""
    volume = open_volume(path, **{k: v for k, v in hints.items() if v is not None})
    overrides = {k: hints[k] for k in ("spacing", "window") if hints.get(k) is not None}
    # hints override what the file states
    return dataclasses.replace(volume, **overrides) if overrides else volume


def cmd_render(args: argparse.Namespace) -> int:
    from .gpu import Raycaster
    from .output import checked_path, write_image

    if args.repeat < 0:
        raise SettingsError(f"--repeat must be >= 0, got {args.repeat}")
    options = {**({} if args.downsample is None else {"downsample": args.downsample}), **_brick_options(args)}
    lights = (Light(),) if args.light == HEADLIGHT else load_lights(args.light)
    placed = getattr(args, "placed", [])
    if placed or args.place:
        request = _scene_request(args, placed, lights)
    elif args.labels:
        request = _label_request(args, lights)
    else:
        request = _volume_request(args, lights)
    if isinstance(request, SceneRequest):
        volume, tf, cuts = request.parts[0].volume, request.parts[0].tf, Cuts()
        what = f"{len(request.parts)} volumes in one frame"
    else:
        volume, tf, cuts = request.volume, request.tf, request.cuts
        what = f"shading {request.settings.shading if request.shading is not None else 'none'}"
    settings = request.settings
    if args.samples is None:
        print(f"--samples auto: {settings.samples} samples per pixel (core.sampling.estimate_samples)")
    error_out = None if args.error_out is None else checked_path(args.error_out)
    with Raycaster(**options) as raycaster:
        if error_out is not None:
            image, indicator = raycaster.render_split_error(request, tuple(args.size))
        else:
            image = raycaster.render_request(request, tuple(args.size))
        times = []
        for _ in range(args.repeat):
            image = raycaster.render_request(request, tuple(args.size))
            times.append(raycaster.last_frame_ms)
        if not np.isfinite(image).all():
            raise VolRayError(
                f"the renderer produced non-finite pixels for {volume.name}, {tf.name}, "
                f"{args.camera or 'the default camera'}, size {args.size[0]}x{args.size[1]}, settings "
                f"{', '.join(f'{k}={v}' for k, v in settings.to_dict().items())} (please report this)")
        out = write_image(args.out, image)
        print(f"wrote {_printable(out)} ({args.size[0]}x{args.size[1]}, {settings.classification}, "
              f"{settings.compositing}{f' s = {settings.iso:g}' if settings.compositing_mode.surface else ''}, "
              f"{what}, "
              f"{settings.rays} rays x {settings.samples} samples"
              f"{f', cuts: {describe_cuts(cuts)} (cap {args.cap})' if cuts else ''}) "
              f"on {raycaster.renderer_name}")
        if error_out is not None:
            _write_indicator(error_out, indicator)
            print(f"wrote {_printable(error_out)} (error indicator, largest {float(indicator.max()):.3g})")
        if times:
            print(f"timing: {raycaster.timing_method}, median of {len(times)} after a warm-up")
            print(f"frame_ms={statistics.median(times):.3f}")
    return 0


def _write_indicator(path: Path, indicator: np.ndarray) -> None:
    """The (H, W) indicator as floats (.npy) or as an opaque grey image (.exr, .png)."""
    from .output import write_image

    if path.suffix.lower() == ".npy":
        try:
            np.save(path, indicator)
        except OSError as e:
            raise SettingsError(f"{path}: cannot write the error indicator ({e.strerror or e})") from None
        return
    write_image(path, np.concatenate([np.repeat(indicator[..., None], 3, axis=-1),
                                      np.ones(indicator.shape + (1,), np.float32)], axis=-1))


def _volume_request(args: argparse.Namespace, lights) -> RenderRequest:
    """The request of --volume (a series' step at --time, with --add-channel's channels)."""
    look = None
    args.volume = args.volume or DEFAULT_VOLUME
    if args.time is not None or is_series_source(args.volume):
        volume, look = _series_volume(args)
    else:
        volume = load_volume(args.volume, _hints(args))
    if args.add_channel:
        volume = stack_channels([volume, *(load_volume(path, _hints(args)) for path in args.add_channel)])
    cuts = cuts_from_arguments(args, volume.extent)
    if volume.channel_count > 1:
        volume, styles, camera = _channel_scene(args, volume)
        tf = styles[0].tf
    else:
        _refuse_channel_options(args, volume)
        styles = None
        volume, tf, camera = _scene(args, volume, look)
    return make_request(volume, tf, camera, settings_from_arguments(args), lights=lights, cuts=cuts,
                        channels=styles)


def _scene_request(args: argparse.Namespace, placed: list[argparse.Namespace],
                   lights: tuple[Light, ...]) -> RenderRequest | SceneRequest:
    """The request of a frame of several volumes (core.scene), lit by ``lights`` (scene space): the first --volume with the
    command line's volume options, each later one with its own; each placed by its --place
    (else at the origin, its own size) and styled as a render of it alone would be (--tf, else
    its first look). The camera: --camera in scene space, else the three-quarter view of the
    frame's box."""
    for given, option in ((args.labels, "--labels"), (args.time is not None, "--time"),
                          (args.cutaway, "--cutaway"), (args.cap != "none", "--cap")):
        if given:
            raise SettingsError(f"{option} does not apply to a frame of several volumes (--volume ... --place)")
    if len(placed) + 1 > MAX_SCENE_VOLUMES:
        raise SettingsError(f"--volume given {len(placed) + 1} times; a frame holds at most {MAX_SCENE_VOLUMES}")
    args.volume = args.volume or DEFAULT_VOLUME
    first = load_volume(args.volume, _hints(args))
    if args.add_channel:
        first = stack_channels([first, *(load_volume(path, _hints(args)) for path in args.add_channel)])
    volumes = [_placed(args, first)]
    for own in placed:
        for given, option in ((own.cutaway, "--cutaway"), (own.cap != "none", "--cap")):
            if given:
                raise SettingsError(f"--volume {_printable(own.volume)}: {option} does not apply to a frame "
                                    "of several volumes")
        try:
            volumes.append(_placed(own, load_volume(own.volume, _hints(own))))
        except VolRayError as e:
            raise SettingsError(f"--volume {_printable(own.volume)}: {e}") from None
    if args.camera:
        camera = Camera.load(args.camera)
    else:
        scene_to_frame, extent = scene_frame(volumes)
        camera = camera_in(default_camera(extent), scene_to_frame)
    return make_scene_request(volumes, camera, settings_from_arguments(args), lights=lights)


def _placed(args: argparse.Namespace, volume: Volume) -> PlacedVolume:
    """One volume of a frame: its --place, cuts, and --tf / --window / --channel-window or first look."""
    matrix = None
    if args.place:
        try:
            matrix = placement(args.place[:3], args.place[3:], volume)
        except SettingsError as e:
            raise SettingsError(f"--place {' '.join(f'{v:g}' for v in args.place)}: {e}") from None
    cuts = cuts_from_arguments(args, volume.extent)
    if volume.channel_count > 1:
        volume, styles, _ = _channel_scene(args, volume, frame=False)
        return PlacedVolume(volume, styles[0].tf, matrix, channels=tuple(styles), cuts=cuts)
    _refuse_channel_options(args, volume)
    volume, tf, _ = _scene(args, volume, frame=False)
    return PlacedVolume(volume, tf, matrix, cuts=cuts)


def _label_request(args: argparse.Namespace, lights) -> RenderRequest:
    """The request of the label map --labels styled by --label-colors (else the file's own
    table) in --label-mode, over or of --volume (its TF and window as a plain render's)."""
    for given, option in ((args.time is not None, "--time"), (args.add_channel, "--add-channel"),
                          (args.channel_window, "--channel-window"),
                          (args.crop or args.clip_plane or args.cutaway, "cuts")):
        if given:
            raise SettingsError(f"{option} does not apply with --labels")
    labels = load_volume(args.labels, {**_hints(args), "window": None})
    table = load_label_colors(args.label_colors) if args.label_colors else table_of(labels)
    intensity, tf, camera = None, None, None
    if args.volume:
        intensity, tf, camera = _scene(args, load_volume(args.volume, _hints(args)))
    if args.camera:
        camera = Camera.load(args.camera)
    try:
        return make_label_request(labels, table, camera or default_camera(labels.extent),
                                  settings_from_arguments(args), mode=args.label_mode, intensity=intensity,
                                  tf=tf, lights=lights)
    except VolRayError as e:
        raise SettingsError(f"--labels {_printable(args.labels)}: {e}") from None


def _series_volume(args: argparse.Namespace) -> tuple[Volume, Volume]:
    """(the volume at --time of the series --volume names, the volume its first look is made of:
    a few steps, so every --time gets one window, transfer function and camera)."""
    hints = {k: v for k, v in _hints(args).items() if v is not None}
    series = open_series(args.volume, **hints)
    when = time_of(0 if args.time is None else args.time, len(series))
    volume = volume_at(when, series.read)
    overrides = {k: hints[k] for k in ("spacing", "window") if k in hints}
    volume = dataclasses.replace(volume, **overrides) if overrides else volume
    return volume, series.look_volume()


def _scene(args: argparse.Namespace, volume: Volume, look_volume: Volume | None = None,
           frame: bool = True) -> tuple[Volume, TransferFunction, Camera | None]:
    """(volume, transfer function, camera) of a render. Without --tf the data's first look
    (core.histogram.first_look; of ``look_volume`` where given: a series' few steps) gives the
    TF and, unless --window, the value window, and without --camera the camera frames what
    that TF shows; the default volume keeps the built-in TF and camera (the README's picture,
    tools/make_readme_image.py). frame=False: no camera (None), for a volume of a frame of several."""
    if args.tf and len(args.tf) > 1:
        raise SettingsError(f"--tf: {len(args.tf)} given for {volume.name}, a volume of one channel")
    if args.tf:
        tf = TransferFunction.load(args.tf[0])
    elif args.volume == DEFAULT_VOLUME:
        tf = default_transfer_function()
    else:
        look = first_look(look_volume or volume)
        tf = look.transfer_function
        if args.window is None:
            volume = dataclasses.replace(volume, window=look.window)
        if not frame:
            return volume, tf, None
        if not args.camera:
            framed = volume if look_volume is None else dataclasses.replace(look_volume, window=volume.window)
            return volume, tf, framing_camera(framed, tf)
    if not frame:
        return volume, tf, None
    return volume, tf, Camera.load(args.camera) if args.camera else default_camera(volume.extent)


def _channel_scene(args: argparse.Namespace, volume: Volume,
                   frame: bool = True) -> tuple[Volume, list[ChannelStyle], Camera | None]:
    """(volume, its channels' styles, camera) of a multi-channel render: --tf once per channel
    (or one for all), else each channel's first look in its own colour; each channel's window
    from --channel-window, else --window, else its first look (or its own, with --tf); the
    camera frames the first channel's visible part unless --camera."""
    count = volume.channel_count
    if len(args.tf or []) not in (0, 1, count):
        raise SettingsError(f"--tf: {len(args.tf)} given for {volume.name}, a volume of {count} channels "
                            "(give one for every channel, or one per channel)")
    tfs = [TransferFunction.load(path) for path in args.tf or []]
    windows: list = [tuple(args.window) if args.window else None] * count
    for index, lo, hi in args.channel_window or []:
        windows[_channel_number(f"{index:g}", "--channel-window", volume) - 1] = (lo, hi)
    looks = None if tfs else first_look_styles(volume)
    blends: dict[int, str] = {}
    for index, blend in args.channel_blend or []:
        blends[_channel_number(index, "--channel-blend", volume) - 1] = blend
    weights = {_channel_number(index, "--channel-weight", volume) - 1: weight
               for index, weight in args.channel_weight or []}
    hidden = {_channel_number(index, "--hide-channel", volume) - 1 for index in args.hide_channel or []}
    styles = []
    for index in range(count):
        tf = looks[index].tf if looks else tfs[0] if len(tfs) == 1 else tfs[index]
        if windows[index] is None and looks:
            windows[index] = looks[index].window
        style = ChannelStyle(tf, windows[index], visible=index not in hidden, weight=weights.get(index, 1.0),
                             blend=blends.get(index, "media"))
        for option, given in (("--channel-blend", index in blends), ("--channel-weight", index in weights)):
            if given:
                style.checked(f"{option} {index + 1}")
        styles.append(style)
    volume = volume.with_windows(windows)
    if not frame:
        return volume, styles, None
    if args.camera:
        return volume, styles, Camera.load(args.camera)
    return volume, styles, framing_camera(volume.channel_volume(0), styles[0].tf)


def _refuse_channel_options(args: argparse.Namespace, volume: Volume) -> None:
    """SettingsError where a channel option is given for a one-channel volume."""
    for option in ("--channel-window", *CHANNEL_STYLE_OPTIONS):
        if getattr(args, option[2:].replace("-", "_")):
            raise SettingsError(f"{option}: {volume.name} has one channel"
                                f"{' (use --window)' if option == '--channel-window' else ''}")


def _channel_number(index: float | str, option: str, volume: Volume) -> int:
    """Channel ``index`` (1 = the first) of ``volume`` as an int; SettingsError naming ``option``
    where it is no channel of the volume."""
    count = volume.channel_count
    try:
        number = float(index)
    except ValueError:
        number = float("nan")
    if not number.is_integer() or not 1 <= number <= count:
        shown = f"{index:g}" if isinstance(index, float) else index
        raise SettingsError(f"{option}: channel {shown} of {volume.name}, which has channels 1..{count}")
    return int(number)


def _printable(path: object) -> str:
    """A file name as stdout can print it (a name that is not UTF-8 shows its escapes)."""
    return str(path).encode("utf-8", "backslashreplace").decode("utf-8")


def cmd_info(args: argparse.Namespace) -> int:
    """What a volume file holds, from its header alone (milliseconds for any claimed size);
    ``--range`` also reads the voxels for their value range and the default window."""
    from .io import header_of, printable, read_header
    from .limits import describe_bytes

    hints = _hints(args)
    if args.series or is_series_source(args.path):
        return _series_info(args, hints)
    if args.range:
        volume = load_volume(args.path, hints)
        header, window = header_of(volume), volume.window
        lo, hi = volume.value_range()
    else:
        header = read_header(args.path, **{k: v for k, v in hints.items() if v is not None})
        window = hints["window"]
        if window is None and header.volume_dtype == np.uint8:  # needs no voxels
            window = (0.0 - header.value_offset, 255.0 - header.value_offset)
    info = {"dims": list(header.dims), "dtype": header.volume_dtype.name,
            "spacing": list(header.spacing), "window": list(window) if window else None,
            "extent": [round(float(v), 6) for v in header.extent], "format": header.format,
            "claimed_bytes": header.claimed_bytes,
            "metadata": {k: v for k, v in header.metadata.items() if isinstance(v, (str, int, float))}}
    if header.channels:
        info["channels"] = [c.name for c in header.channels]
    if args.range:
        info["range"] = [lo, hi]
    if args.json:  # JSON escapes every control character itself
        print(json.dumps(info))
        return 0
    lines = [printable(args.path),
             f"  dims     {' '.join(map(str, info['dims']))} (W H D)",
             f"  dtype    {info['dtype']}" + (f" (stored as {header.dtype.newbyteorder('=').name})"
                                              if header.dtype.newbyteorder("=") != header.volume_dtype else ""),
             f"  spacing  {' '.join(f'{v:g}' for v in info['spacing'])}",
             f"  format   {header.format}",
             f"  claims   {describe_bytes(header.claimed_bytes)} of voxels"]
    if header.channels:
        lines.append(f"  channels {len(header.channels)}: {', '.join(printable(c.name) for c in header.channels)}")
    if args.range:
        lines.append(f"  range    {lo:g} .. {hi:g}")
    lines.append(f"  window   {window[0]:g} .. {window[1]:g}" if window else
                 "  window   the value range (--range reads it)")
    lines += [f"  {printable(k):<8} {printable(v)}" for k, v in info["metadata"].items()]
    if args.range:
        lines += ["  histogram", text_histogram(volume)]
    print("\n".join(lines))
    return 0


def _series_info(args: argparse.Namespace, hints: dict) -> int:
    """The steps of a time series: each one's file (and time point), dims and type from its
    header, and with --range its value range (every step is read)."""
    from .io import printable, read_header

    series = open_series(args.path, **{k: v for k, v in hints.items() if v is not None})
    steps, headers = [], {}
    for index, step in enumerate(series.steps):
        if args.range:
            stats = series.statistics(index)
            dims, dtype, extra = stats.dims, stats.dtype, {"range": list(stats.value_range)}
        else:  # the time points of one file share its header
            if step.path not in headers:
                headers[step.path] = read_header(step.path, **series.hints, **step.hints())
            header = headers[step.path]
            dims, dtype, extra = header.dims, header.volume_dtype.name, {}
        steps.append({"index": index, "path": str(step.path), "time_index": step.time_index,
                      "dims": list(dims), "dtype": dtype, **extra})
    if args.json:
        print(json.dumps({"series": series.name, "count": len(steps), "steps": steps}))
        return 0
    lines = [f"{printable(args.path)}: a time series of {len(steps)} step{'s' if len(steps) > 1 else ''}"]
    for step, entry in zip(series.steps, steps, strict=True):
        value_range = f"  range {entry['range'][0]:g} .. {entry['range'][1]:g}" if args.range else ""
        lines.append(f"  {entry['index']:>5}  {printable(step.label)}  {' x '.join(map(str, entry['dims']))} "
                     f"{entry['dtype']}{value_range}")
    print("\n".join(lines))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    return bench_main(args)


def main(argv: list[str] | None = None) -> int:
    argv, placed = split_volumes(sys.argv[1:] if argv is None else list(argv))
    args = build_parser().parse_args(argv)
    if placed:
        args.placed = placed
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            if getattr(args, "memory_budget", None) is not None:
                set_memory_budget(parse_bytes(args.memory_budget, "--memory-budget"))
            return {"render": cmd_render, "info": cmd_info, "bench": cmd_bench}[args.command](args)
        except VolRayError as e:
            print(f"error: {_one_line(e)}", file=sys.stderr)
            return 2


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """VolRay's warnings as one line; others as Python shows them."""
    if issubclass(category, VolRayWarning):
        print(f"warning: {_one_line(message)}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _one_line(message: object) -> str:
    return " ".join(str(message).split())
