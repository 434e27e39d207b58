"""``scene.volray``: how VolRay takes part in a scene's final frames, and its panel in Render
properties (for every engine)."""

import bpy
from bpy.props import BoolProperty, PointerProperty


class VolRaySceneSettings(bpy.types.PropertyGroup):
    composite: BoolProperty(
        name="Composite Volumes", default=True,
        description="With another render engine (Cycles, EEVEE, Workbench), ray-cast the VolRay volumes "
                    "and composite them into its frames, depth-correct against opaque meshes")
    skip_invalid: BoolProperty(
        name="Skip Invalid Volumes", default=False,
        description="Render without volumes whose file is missing or unreadable or whose settings are "
                    "invalid, with a warning, instead of failing the render")
    layer_of: PointerProperty(
        name="Volume Layer Of", type=bpy.types.Scene, options={"HIDDEN"},
        description="Set on the hidden scene that renders another scene's volumes for its compositor")


class RenderPanel(bpy.types.Panel):
    """Render properties > VolRay, for every engine"""

    bl_idname = "VOLRAY_RENDER_PT_volumes"
    bl_label = "VolRay"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False
        from .panels import draw_scene_settings

        draw_scene_settings(layout, context.scene)


CLASSES = (VolRaySceneSettings, RenderPanel)


def register() -> None:
    bpy.types.Scene.volray = PointerProperty(type=VolRaySceneSettings)


def unregister() -> None:
    del bpy.types.Scene.volray
