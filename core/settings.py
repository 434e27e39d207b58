"""Render settings, validated once so that no absurd value reaches the GPU."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from .errors import SettingsError
from .transfer import check_table_size

CLASSIFICATIONS = ("post", "preint", "preint-approx")
COMPOSITINGS = ("ftb", "btf", "mip")
OPACITIES = ("exp", "taylor")
MAX_RAYS = 16
# More samples per ray than this would only hang the GPU (and trip the driver's watchdog).
MAX_SAMPLES = 16384
MAX_PREINT_TABLE = 1024


@dataclass(frozen=True)
class RenderSettings:
    """How to ray-cast; the names and meanings are the CLI's.

    samples: samples per pixel along the box diagonal, shared by the ``rays`` rays of a pixel,
    so one ray steps d = rays * diagonal / samples. termination: front-to-back stops once the
    accumulated opacity reaches it (1 disables early termination). table_size: entries of the
    1D transfer-function table; the 2D pre-integration table uses min(table_size, 1024)^2.
    empty_skipping: rays jump over bricks of voxels the transfer function makes invisible
    (exact: those segments contribute nothing).
    """

    classification: str = "preint"
    compositing: str = "ftb"
    rays: int = 4
    samples: int = 512
    jitter: bool = True
    coherence: bool = True
    opacity: str = "exp"
    termination: float = 0.99
    table_size: int = 256
    empty_skipping: bool = True

    def __post_init__(self) -> None:
        for name, value, allowed in (("classification", self.classification, CLASSIFICATIONS),
                                     ("compositing", self.compositing, COMPOSITINGS),
                                     ("opacity", self.opacity, OPACITIES)):
            if value not in allowed:
                raise SettingsError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
        if not _is_int(self.rays) or not 1 <= self.rays <= MAX_RAYS:
            raise SettingsError(f"rays must be an integer in 1..{MAX_RAYS}, got {self.rays!r}")
        if not _is_int(self.samples) or not self.rays <= self.samples <= MAX_SAMPLES * self.rays:
            raise SettingsError(
                f"samples must be an integer from rays ({self.rays}) to {MAX_SAMPLES} per ray, "
                f"got {self.samples!r}")
        if not isinstance(self.termination, (int, float)) or not 0.0 < self.termination <= 1.0:
            raise SettingsError(f"termination must lie in (0, 1], got {self.termination!r}")
        check_table_size(self.table_size)

    @property
    def preint_table_size(self) -> int:
        return min(self.table_size, MAX_PREINT_TABLE)

    def step(self, diagonal: float) -> float:
        """The step d of one ray, in box units."""
        return self.rays * diagonal / self.samples

    def replace(self, **changes) -> RenderSettings:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
