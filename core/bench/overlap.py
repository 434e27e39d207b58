"""Section 16: overlapping volumes (core/scene.py). What the frame of a small volume inside a big
one costs against the sum of their separate frames: the big one alone at its own samples, as the
frame marches it (one channel, no empty-space skipping) and at the frame's finest samples, the
small one alone, and the two in one integral (each piece of a ray at the step of the finest
volume in it: the big one's own outside the small one's box); timed interleaved, built-in
volumes (always measurable)."""

from __future__ import annotations

import numpy as np

from ..builtin import builtin_volume
from ..camera import default_camera
from ..channels import ChannelStyle
from ..request import make_request
from ..scene import PlacedVolume, make_scene_request
from ..transfer import ControlPoint, TransferFunction, peak
from .config import render_settings
from .context import BenchContext
from .results import OverlapSection, OverlapTiming, Section
from .timing import target, time_rounds

BIG, BIG_DIMS = "marschner-lobb", (96, 96, 96)
SMALL, SMALL_DIMS = "tori", (48, 48, 48)
SMALL_SIDE = 0.4  # of the big box's side, turned SMALL_TURN radians about z, at its centre
SMALL_TURN = 0.5
SAMPLES = 256
CLASSIFICATION = "preint"
BIG_FINE = "big alone at the frame's samples"
MIXTURE = "big alone as one channel, no skipping"


def small_inside() -> np.ndarray:
    """The small volume's box -> scene affine: side SMALL_SIDE, turned, centred in the unit box."""
    turn, centre, back = np.eye(4), np.eye(4), np.eye(4)
    turn[:2, :2] = [[np.cos(SMALL_TURN), -np.sin(SMALL_TURN)], [np.sin(SMALL_TURN), np.cos(SMALL_TURN)]]
    centre[:3, 3], back[:3, 3] = 0.5, -0.5
    return centre @ turn @ np.diag([SMALL_SIDE] * 3 + [1.0]) @ back


def haze() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0.2, 0.3, 0.9), 0.0), ControlPoint(1.0, (0.9, 0.6, 0.3), 0.08)],
                            name="haze")


def shell() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, (0, 0, 0), 0.0), *peak(0.5, 0.05, (1.0, 0.5, 0.2), 0.9),
                             ControlPoint(1.0, (0, 0, 0), 0.0)], name="shell")


def run(ctx: BenchContext) -> Section:
    cfg, rc = ctx.config, ctx.raycaster
    big, small = builtin_volume(BIG, dims=BIG_DIMS), builtin_volume(SMALL, dims=SMALL_DIMS)
    camera = default_camera(big.extent)
    settings = render_settings(classification=CLASSIFICATION, samples=SAMPLES)
    placed_big, placed_small = PlacedVolume(big, haze()), PlacedVolume(small, shell(), small_inside())
    scene = make_scene_request([placed_big, placed_small], camera, settings)
    requests = {"big alone": make_scene_request([placed_big], camera, settings),
                BIG_FINE: make_request(big, haze(), camera,
                                                                  settings.replace(samples=scene.settings.samples)),
                # what a frame of several marches the big one as outside the small one's box: a
                # channel at its own step, no empty-space skipping
                MIXTURE: make_request(big, None, camera, settings.replace(empty_skipping=False),
                                      channels=(ChannelStyle(haze()),)),
                "small alone": make_scene_request([placed_small], camera, settings),
                "both in one frame": scene}
    fbo = target(rc, cfg.timing_size)
    frames = {key: (lambda request=request: rc.draw_request(fbo, request)) for key, request in requests.items()}
    with ctx.progress(len(frames) * (cfg.warmup + cfg.timing_repeats), "overlap") as bar:
        timings = time_rounds(frames, cfg.timing_repeats, cfg.warmup, bar.update)
    ms = {key: timing.median_ms for key, timing in timings.items()}
    return OverlapSection(
        big=f"builtin:{BIG} {'x'.join(map(str, BIG_DIMS))}", small=f"builtin:{SMALL} {'x'.join(map(str, SMALL_DIMS))}",
        settings=f"{CLASSIFICATION}, {SAMPLES} samples over each volume's own diagonal, {settings.rays} rays",
        frame_samples=scene.settings.samples, size=list(cfg.timing_size), repeats=cfg.timing_repeats,
        timings=[OverlapTiming(frame=key, frame_ms=value) for key, value in ms.items()],
        over_separate=ms["both in one frame"] / (ms["big alone"] + ms["small alone"]),
        over_separate_at_frame_samples=ms["both in one frame"] / (ms[BIG_FINE]
                                                                  + ms["small alone"]))
