"""Section 14: the cost of each visible channel. One field as a plain one-channel volume and as
2, 4 and 8 identical channels, each of weight 1 / (channels shown), so that every frame is the
same image (media extinctions add: the shown channels' sum is the one channel's) with the same
fetches and segments and only the channels classified per segment differ; and 4 channels with 1
or 3 of them hidden. Timed interleaved on one GL context (FTB, post and preint, empty-space
skipping on and off), each as a ratio to the one-channel frame of its mode, with the work
counted (fetches, segments, table reads: the COUNT_WORK builds)."""

from __future__ import annotations

import numpy as np

from ..camera import default_camera
from ..channels import ChannelStyle
from ..request import RenderRequest, make_request
from ..transfer import ControlPoint, TransferFunction
from ..volume import Volume
from .config import render_settings
from .context import BenchContext
from .instrumentation import COUNT_TABLE_READS, FETCHES, SEGMENTS, TABLE_READS, work_counts
from .results import ChannelCost, ChannelFrame
from .scenes import blobs
from .timing import time_rounds

DIMS = (128, 128, 128)
SAMPLES = 256
RAYS = 1  # a ray a pixel: the frame's time is its samples' (coherence has no second ray to trim)
CLASSIFICATIONS = ("post", "preint")
# (channels of the volume, of them hidden); (1, 0) is the plain one-channel volume
FRAMES = ((1, 0), (2, 0), (4, 0), (8, 0), (4, 1), (4, 3))
# the field's transparent background (below VISIBLE_FROM) around a rising glow, so that
# skipping has empty bricks to jump
VISIBLE_FROM, GLOW_ALPHA, GLOW_COLOUR = 0.2, 0.6, (1.0, 0.55, 0.2)


def glow() -> TransferFunction:
    return TransferFunction([ControlPoint(0.0, GLOW_COLOUR, 0.0), ControlPoint(VISIBLE_FROM, GLOW_COLOUR, 0.0),
                             ControlPoint(1.0, GLOW_COLOUR, GLOW_ALPHA)], name="glow")


def field() -> Volume:
    """The smooth blobs (core/bench/scenes.py) quantised to 8 bits, as fluorescence data is."""
    data = np.rint(blobs(DIMS).data * 255.0).astype(np.uint8)
    return Volume(data, window=(0.0, 255.0), name="blobs (8-bit)")


def channel_volume(single: Volume, channels: int) -> Volume:
    return Volume(np.stack([single.data] * channels, axis=-1), window=single.window, name=f"{channels} channels")


def styles(channels: int, hidden: int) -> list[ChannelStyle]:
    """The channels' styles: the last ``hidden`` hidden, the shown ones of weight 1 / shown."""
    weight = 1.0 / (channels - hidden)
    return [ChannelStyle(glow(), weight=weight, visible=index < channels - hidden) for index in range(channels)]


def run(ctx: BenchContext) -> ChannelCost:
    cfg, rc = ctx.config, ctx.raycaster
    single = field()
    camera = default_camera(single.extent)
    volumes = {channels: channel_volume(single, channels) for channels, _ in FRAMES if channels > 1}
    requests: dict[tuple, RenderRequest] = {}
    for classification in CLASSIFICATIONS:
        for skipping in (True, False):
            settings = render_settings(classification=classification, compositing="ftb", samples=SAMPLES,
                                       rays=RAYS, empty_skipping=skipping)
            for channels, hidden in FRAMES:
                key = (channels, hidden, classification, skipping)
                requests[key] = (make_request(single, glow(), camera, settings) if channels == 1 else
                                 make_request(volumes[channels], None, camera, settings,
                                              channels=styles(channels, hidden)))
    fbo = rc.target(cfg.timing_size)
    with ctx.progress(len(requests) * (cfg.warmup + cfg.timing_repeats), "channels") as bar:
        timings = time_rounds({key: (lambda r=request: rc.draw_request(fbo, r)) for key, request in requests.items()},
                              cfg.timing_repeats, cfg.warmup, bar.update)
    images = {key: rc.render_request(request, cfg.timing_size) for key, request in requests.items()}
    frames = []
    for key, request in requests.items():
        channels, hidden, classification, skipping = key
        one = (1, 0, classification, skipping)
        work = work_counts(rc, request, cfg.timing_size, build=COUNT_TABLE_READS).sum(axis=(0, 1))
        frame_ms = timings[key].median_ms
        frames.append(ChannelFrame(channels=channels, hidden=hidden, classification=classification, skipping=skipping,
                                   frame_ms=frame_ms, ratio=frame_ms / timings[one].median_ms,
                                   fetches=float(work[FETCHES]), segments=float(work[SEGMENTS]),
                                   table_reads=float(work[TABLE_READS]),
                                   difference=float(np.abs(images[key] - images[one]).max())))
    example = requests[(1, 0, CLASSIFICATIONS[0], True)].settings
    return ChannelCost(volume=f"{single.name}, {'x'.join(map(str, DIMS))}", tf=glow().name, size=list(cfg.timing_size),
                       samples=SAMPLES, repeats=cfg.timing_repeats,
                       settings=f"FTB, {SAMPLES} samples, {example.rays} ray per pixel, early termination at "
                                f"{example.termination:g}", frames=frames)
