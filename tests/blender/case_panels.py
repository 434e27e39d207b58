"""The 3D view's sidebar tab and the render panel, drawn into a layout that records what it is
asked to show (no window here), each property checked against Blender's own definitions."""

from types import SimpleNamespace

import bpy
import pytest
from bpy_harness import RecordingLayout, engine_id


def _draw(panel, context):
    calls = []
    layout = RecordingLayout(calls)
    me = SimpleNamespace(layout=layout, split_layout=lambda: layout)
    if hasattr(panel, "poll"):
        assert panel.poll(context)
    panel.draw(me, context)
    return calls


def _checked(calls):
    """The (data, property) pairs shown; every one a real property, every operator and menu
    a registered one."""
    shown = []
    for name, args, _options in calls:
        if name in ("prop", "template_color_ramp"):
            data, prop = args[:2]
            assert prop in data.bl_rna.properties, (data, prop)
            shown.append((data, prop))
        elif name in ("operator", "operator_menu_enum"):
            module, op = args[0].split(".")
            assert hasattr(getattr(bpy.ops, module), op), args[0]
        elif name == "menu":
            assert hasattr(bpy.types, args[0]), args[0]
    return shown


def test_the_sidebar_tab_shows_the_selected_volume(volray):
    obj = volray.addon.api.add_builtin("tori")
    panels = volray.addon.sidebar
    context = SimpleNamespace(active_object=obj, object=obj, scene=bpy.context.scene)
    assert {p.bl_category for p in (panels.SidebarPanel, panels.SidebarTransferPanel)} == {"VolRay"}
    assert all(getattr(bpy.types, p.bl_idname).bl_region_type == "UI" for p in
               (panels.SidebarPanel, panels.SidebarTransferPanel, panels.SidebarSettingsPanel))
    shown = [(d, p) for panel in (panels.SidebarPanel, panels.SidebarTransferPanel, panels.SidebarSettingsPanel,
                                  panels.SidebarScenePanel) for d, p in _checked(_draw(panel, context))]
    names = {p for _, p in shown}
    assert {"source", "window", "opacity_unit", "classification", "compositing", "rays", "samples",
            "samples_auto", "composite", "skip_invalid"} <= names
    ramp = [d for d, p in shown if p == "color_ramp"]
    assert ramp == [volray.addon.objects.ramp_node(obj)]  # the selected volume's own ramp
    transfer = _draw(panels.SidebarTransferPanel, context)
    assert ("menu", (volray.addon.presets.PresetsMenu.bl_idname,)) in [(n, a) for n, a, _ in transfer]


def test_without_a_volume_the_tab_offers_one(volray):
    panels = volray.addon.sidebar
    context = SimpleNamespace(active_object=bpy.data.objects["Cube"], scene=bpy.context.scene)
    calls = _draw(panels.SidebarPanel, context)
    _checked(calls)
    assert any(name == "operator_menu_enum" for name, _, _ in calls)
    assert not panels.SidebarTransferPanel.poll(context)


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE", "VOLRAY"])
def test_the_render_panel_has_the_scene_settings(volray, engine):
    bpy.context.scene.render.engine = engine_id(engine)
    shown = _checked(_draw(volray.addon.scene_settings.RenderPanel, SimpleNamespace(scene=bpy.context.scene)))
    assert {p for _, p in shown} == {"composite", "skip_invalid"}


def test_the_properties_panels_show_every_render_setting(volray):
    """Drawn from the core's schema: every setting (and every Auto toggle) in one of the
    object's panels, each once."""
    import importlib

    settings = importlib.import_module(volray.core.__name__ + ".settings")
    obj = volray.addon.api.add_builtin("tori")
    context = SimpleNamespace(active_object=obj, object=obj, scene=bpy.context.scene)
    panels = volray.addon.panels
    shown = [p for panel in (panels.RayCastingPanel, panels.AdvancedPanel) for d, p in _checked(_draw(panel, context))
             if d == obj.volray]
    expected = [*settings.SETTINGS, *(name + "_auto" for name, spec in settings.SETTINGS.items() if spec.auto)]
    assert sorted(shown) == sorted(expected)
    sidebar = {p for d, p in _checked(_draw(volray.addon.sidebar.SidebarSettingsPanel, context))}
    assert sidebar == {n for n, spec in settings.SETTINGS.items() if settings.GROUPS[spec.group].sidebar} | {"samples_auto"}
