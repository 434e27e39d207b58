"""The add-on's preferences (Edit > Preferences > Add-ons > VolRay)."""

import bpy
from bpy.props import BoolProperty, IntProperty

# the add-on's package: bl_ext.<repo>.volray for an extension (this module is its .addon)
ADDON_PACKAGE = __package__.rpartition(".")[0]
SERIES_CACHE_MIB = 1024  # the decoded steps one time series keeps by default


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

    def draw(self, context: bpy.types.Context) -> None:
        self.layout.prop(self, "allow_external_data")
        self.layout.prop(self, "series_cache")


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


CLASSES = (VolRayPreferences,)
