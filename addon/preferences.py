"""The add-on's preferences (Edit > Preferences > Add-ons > VolRay)."""

import bpy
from bpy.props import BoolProperty

# the add-on's package: bl_ext.<repo>.volray for an extension (this module is its .addon)
ADDON_PACKAGE = __package__.rpartition(".")[0]


class VolRayPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    allow_external_data: BoolProperty(
        name="Allow External Data Files", default=False,
        description="Let a volume header (NRRD, MetaImage, .dat) name a data file outside its own "
                    "folder: an absolute path, '..', a link out of it. Off, a volume or .blend "
                    "received from someone cannot turn other local files into pixels")

    def draw(self, context: bpy.types.Context) -> None:
        self.layout.prop(self, "allow_external_data")


def allow_external_data() -> bool:
    """Whether the user opted in to data files outside their header's folder."""
    addon = bpy.context.preferences.addons.get(ADDON_PACKAGE)
    preferences = getattr(addon, "preferences", None)
    return bool(getattr(preferences, "allow_external_data", False))


CLASSES = (VolRayPreferences,)
