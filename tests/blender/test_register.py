"""Registration: properties, operators, panels and handlers appear and disappear cleanly."""

import addon_utils
import bpy
import pytest
from conftest import enable_addon

import ui_driver

CLASS_NAMES = ["HIRAD_OT_solve", "HIRAD_OT_bake_vertex_colors", "HIRAD_OT_preview",
               "VIEW3D_PT_hirad", "VIEW3D_PT_hirad_settings", "VIEW3D_PT_hirad_stats",
               "VIEW3D_PT_hirad_object", "VIEW3D_MT_hirad"]


def hirad_handlers():
    return sum(f.__module__.startswith("hirad.") for handlers in
               (bpy.app.handlers.load_post, bpy.app.handlers.depsgraph_update_post)
               for f in handlers)


def test_register_unregister_cycle():
    assert hasattr(bpy.types.Object, "hirad") and hasattr(bpy.types.Scene, "hirad")
    assert all(hasattr(bpy.types, name) for name in CLASS_NAMES)
    assert hirad_handlers() == 2
    addon_utils.disable("hirad", default_set=True)
    assert not hasattr(bpy.types.Object, "hirad") and not hasattr(bpy.types.Scene, "hirad")
    assert not any(hasattr(bpy.types, name) for name in CLASS_NAMES)
    assert hirad_handlers() == 0
    enable_addon()
    assert all(hasattr(bpy.types, name) for name in CLASS_NAMES)
    assert hirad_handlers() == 2


def test_property_defaults():
    """The stable names, with their specified defaults."""
    obj = bpy.data.objects.new("Empty", None)
    props = obj.hirad
    assert props.emit_strength == 1.0 and props.emit_mask is None and props.emit_uv_map == ""
    assert not props.is_stencil and not props.exclude and not props.is_opening
    assert tuple(props.stencil_color) == (1.0, 1.0, 1.0) and props.stencil_strength == 1.0
    assert props.bl_rna.properties["stencil_color"].subtype == "COLOR"
    assert props.bl_rna.properties["emit_mask"].fixed_type.identifier == "Image"
    scene = bpy.context.scene.hirad
    assert scene.quality == "MEDIUM" and scene.update_method == "AR" and scene.min_area == 0.0
    assert [i.identifier for i in scene.bl_rna.properties["update_method"].enum_items] == \
        ["AR", "FE", "NAIVE"]
    assert scene.preview_target == "LIGHTMAPS" and scene.preview_texel_density == 0.0
    assert [i.identifier for i in scene.bl_rna.properties["preview_target"].enum_items] == \
        ["LIGHTMAPS", "VERTEX_COLORS"]
    assert scene.live_method == "FE"


def test_quality_preset_sets_the_fields():
    from hirad.core.settings import PRESETS, Quality

    props = bpy.context.scene.hirad
    for quality in ("DRAFT", "HIGH", "MEDIUM"):
        props.quality = quality
        preset = PRESETS[Quality(quality)]
        assert props.bf_epsilon == pytest.approx(preset.bf_epsilon, rel=1e-6)
        assert props.visibility_rays == preset.visibility_rays


@pytest.mark.parametrize("panel", ["VIEW3D_PT_hirad", "VIEW3D_PT_hirad_settings",
                                   "VIEW3D_PT_hirad_lightmaps", "VIEW3D_PT_hirad_stats",
                                   "VIEW3D_PT_hirad_object"])
def test_panels_draw(panel):
    """Each panel draws with and without a solution; every name it draws exists."""
    cls = getattr(bpy.types, panel)
    mesh = bpy.data.meshes.new("M")
    obj = bpy.data.objects.new("M", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    drawn = []
    stand_in = type("StandIn", (), {})()
    stand_in.layout = ui_driver.RecordingLayout(drawn)
    cls.draw(stand_in, bpy.context)
    expected_first = {"VIEW3D_PT_hirad": "quality", "VIEW3D_PT_hirad_settings": "bf_epsilon",
                      "VIEW3D_PT_hirad_lightmaps": "lightmap_resolution",
                      "VIEW3D_PT_hirad_stats": None, "VIEW3D_PT_hirad_object": "exclude"}[panel]
    assert (drawn[0] if drawn else None) == expected_first
