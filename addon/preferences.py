"""The add-on's preferences (Edit > Preferences > Add-ons > VolRay).

The brick budgets are the CLI's --gpu-budget and --host-budget: byte counts read by the core's
parser (core.limits.parse_bytes: 1G, 512M), empty for the core's own default (the GPU's:
core.gpu.memory, the host's: core.bricks.host_budget)."""

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from ..core.limits import parse_bytes
from .worker import BrickOptions

# the add-on's package: bl_ext.<repo>.volray for an extension (this module is its .addon)
ADDON_PACKAGE = __package__.rpartition(".")[0]
SERIES_CACHE_MIB = 1024  # the decoded steps one time series keeps by default
PYRAMID_CACHE = "16G"  # the pyramids built for bricked volumes the cache folder keeps by default


class VolRayPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    allow_external_data: BoolProperty(
        name="Allow External Data Files", default=False,
        description="Let a volume header (NRRD, MetaImage, .dat) name a data file outside its own "
                    "folder: an absolute path, '..', a link out of it. Off, a volume or .blend "
                    "received from someone cannot turn other local files into pixels")

    series_cache: IntProperty(
        name="Time Series Cache (MiB)", default=SERIES_CACHE_MIB, min=16, max=1 << 20,
        description="Host memory each time series may keep its decoded steps in (the one shown, "
                    "and those read ahead of playback); beyond it the least recently shown go")

    gpu_budget: StringProperty(
        name="GPU Budget", default="",
        description="GPU memory for a volume's texture or brick pool, such as 1G or 512M (the CLI's "
                    "--gpu-budget); a volume beyond it renders bricked, coarser where the pool is full. "
                    "Empty: the core's default (a share of what the driver reports free)")

    host_budget: StringProperty(
        name="Host Brick Cache", default="",
        description="Host memory for each bricked volume's cached bricks, such as 2G (the CLI's "
                    "--host-budget). Empty: the core's default (a quarter of the memory budget)")

    pyramid_folder: StringProperty(
        name="Pyramid Cache Folder", default="", subtype="DIR_PATH",
        description="Where the coarser levels built for a memory-mapped bricked volume are kept for "
                    "the next session. Empty: the core's (VOLRAY_CACHE, else ~/.cache/volray/pyramids)")

    pyramid_cache: StringProperty(
        name="Pyramid Cache Size", default=PYRAMID_CACHE,
        description="Disk space the pyramid cache folder may take, such as 16G; beyond it the least "
                    "recently built pyramids are removed. Empty: no limit")

    def draw(self, context: bpy.types.Context) -> None:
        self.layout.prop(self, "allow_external_data")
        self.layout.prop(self, "series_cache")
        col = self.layout.column(heading="Bricked Volumes")
        for name in ("gpu_budget", "host_budget", "pyramid_folder", "pyramid_cache"):
            col.prop(self, name)


def allow_external_data() -> bool:
    """Whether the user opted in to data files outside their header's folder."""
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    preferences = getattr(addon, "preferences", None)
    return bool(getattr(preferences, "allow_external_data", False))


def series_cache_bytes() -> int:
    """The bytes of decoded steps one time series may keep (the preference; its default
    without the add-on's preferences)."""
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    preferences = getattr(addon, "preferences", None)
    return int(getattr(preferences, "series_cache", SERIES_CACHE_MIB)) << 20


def _preferences():
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    return getattr(addon, "preferences", None)


def _bytes(preferences, name: str) -> int | None:
    """The byte count of preference ``name`` (None where empty), or SettingsError naming it."""
    text = str(getattr(preferences, name, "") or "").strip()
    if not text:
        return None
    label = preferences.bl_rna.properties[name].name
    return parse_bytes(text, f"the VolRay preference {label!r}")


def brick_options(*, bricked: bool = False, full_resolution: bool = False,
                  progressive: float | None = None) -> BrickOptions:
    """The worker's BrickOptions of a call with the preferences' budgets and pyramid cache;
    SettingsError naming a preference that is not a byte count."""
    preferences = _preferences()
    folder = str(getattr(preferences, "pyramid_folder", "") or "").strip()
    cache = _bytes(preferences, "pyramid_cache") if preferences is not None else parse_bytes(PYRAMID_CACHE)
    return BrickOptions(bricked, full_resolution, progressive, _bytes(preferences, "gpu_budget"),
                        _bytes(preferences, "host_budget"), bpy.path.abspath(folder) if folder else None, cache)


CLASSES = (VolRayPreferences,)
