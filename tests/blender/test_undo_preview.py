"""Undo after each operator, and the preview toggle restoring the material slots exactly.

`bpy.ops.x.y('EXEC_DEFAULT', True)` is how a script asks for the undo push an operator with
{'UNDO'} gets when a user runs it; `bpy.ops.ed.undo()` then steps back (both work in
`blender -b`: the memfile undo stack exists without a window system).
"""

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import bake, lightmaps, preview
from hirad.blender.export import export_scene
from hirad.blender.session import SESSION

FAST = dict(quality="CUSTOM", bf_epsilon=1e-2, visibility_rays=4)


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def with_undo(operator):
    return operator("EXEC_DEFAULT", True)


def baked(name="Room"):
    return scenes.color_attribute_values(bpy.data.objects[name].data, bake.ATTRIBUTE)[:, :3]


def set_emission(strength):
    bpy.data.materials["Furnace"].node_tree.nodes["Principled BSDF"].inputs[
        "Emission Strength"].default_value = strength


def test_undo_after_solve_bake_and_preview():
    scenes.furnace_room(0.5, 1.0)
    set_settings(**FAST)
    bpy.ops.ed.undo_push(message="scene")
    hash_before = export_scene(bpy.context).content_hash()

    assert with_undo(bpy.ops.hirad.solve) == {"FINISHED"}
    bpy.ops.ed.undo()  # the solve changed no data: the solution still matches the scene
    assert export_scene(bpy.context).content_hash() == hash_before
    assert SESSION.require_current(bpy.context) is SESSION.result

    assert with_undo(bpy.ops.hirad.solve) == {"FINISHED"}
    assert with_undo(bpy.ops.hirad.bake_vertex_colors) == {"FINISHED"}
    np.testing.assert_allclose(baked(), 2.0, rtol=2e-3)  # E / (1 - rho)
    bpy.ops.ed.undo()
    assert bake.ATTRIBUTE not in bpy.data.objects["Room"].data.attributes
    bpy.ops.ed.redo()
    np.testing.assert_allclose(baked(), 2.0, rtol=2e-3)

    # A second bake over the first, then undo: the first bake's values come back.
    set_emission(2.0)
    assert with_undo(bpy.ops.hirad.solve) == {"FINISHED"}
    assert with_undo(bpy.ops.hirad.bake_vertex_colors) == {"FINISHED"}
    np.testing.assert_allclose(baked(), 4.0, rtol=2e-3)
    bpy.ops.ed.undo()
    np.testing.assert_allclose(baked(), 2.0, rtol=2e-3)

    slots_before = slot_state(bpy.data.objects["Room"])
    bpy.context.scene.hirad.preview_target = "VERTEX_COLORS"
    assert with_undo(bpy.ops.hirad.preview) == {"FINISHED"}
    assert [s.material.name for s in bpy.data.objects["Room"].material_slots] == \
        [preview.MATERIAL_NAME] * 6
    bpy.ops.ed.undo()
    assert slot_state(bpy.data.objects["Room"]) == slots_before
    assert preview.MATERIAL_NAME not in bpy.data.materials
    assert not bpy.context.scene.hirad.preview_active


def slot_state(obj):
    """Every slot's (link, object-level material, mesh-level material) and the mesh's list.

    Reading the object-level material means linking the slot to the object for a moment;
    the link is put back before returning."""
    state = []
    for i, slot in enumerate(obj.material_slots):
        link = slot.link
        slot.link = "OBJECT"
        object_material = slot.material
        slot.link = link
        mesh_material = obj.data.materials[i]
        state.append((link, getattr(object_material, "name", None),
                      getattr(mesh_material, "name", None)))
    return state, len(obj.data.materials)


def build_preview_scene():
    """Objects with DATA and OBJECT links, no slots, and a mesh shared by two objects."""
    lamp = scenes.principled_material("Lamp", (0.5, 0.5, 0.5), (1.0, 1.0, 1.0), 1.0)
    room = scenes.box_room("Mixed", materials={
        "floor": lamp, "ceiling": scenes.diffuse_material("Plain", (0.4, 0.4, 0.4))})
    room.material_slots[1].link = "OBJECT"
    room.material_slots[1].material = scenes.diffuse_material("Override", (0.2, 0.3, 0.4))
    bare = scenes.grid_plane("Bare", cuts=1)
    bare.location.z = 1.0
    shared_a = scenes.grid_plane("SharedA", cuts=1,
                                 material=scenes.diffuse_material("Shared", (0.3, 0.3, 0.3)))
    shared_b = scenes.link(bpy.data.objects.new("SharedB", shared_a.data))
    shared_a.location.z, shared_b.location.z = 2.0, 3.0
    return [room, bare, shared_a, shared_b]


def test_undo_after_the_lightmap_preview():
    scenes.furnace_room(0.5, 1.0)
    set_settings(**FAST, preview_texel_density=4.0)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="solved")
    slots_before = slot_state(bpy.data.objects["Room"])
    assert with_undo(bpy.ops.hirad.preview) == {"FINISHED"}
    marks = [s.material.get(preview.LIGHTMAP_MARK) for s in bpy.data.objects["Room"].material_slots]
    assert marks == ["Room"] * 6
    # The furnace's radiance 2 everywhere, in every texel of the image.
    image = lightmaps.find_lightmap_image("Room")
    rgb = np.array(image.pixels[:]).reshape(-1, 4)[:, :3]
    np.testing.assert_allclose(rgb[rgb.sum(axis=1) > 0], 2.0, rtol=2e-3)
    bpy.ops.ed.undo()
    assert slot_state(bpy.data.objects["Room"]) == slots_before
    assert not bpy.context.scene.hirad.preview_active
    assert not [m for m in bpy.data.materials if m.get(preview.LIGHTMAP_MARK) is not None]


@pytest.mark.parametrize("target", ["VERTEX_COLORS", "LIGHTMAPS"])
def test_preview_toggle_restores_material_slots_exactly(target):
    objects = build_preview_scene()
    set_settings(**FAST, preview_target=target, preview_texel_density=4.0)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.bake_vertex_colors() == {"FINISHED"}
    before = {obj.name: slot_state(obj) for obj in objects}
    materials_before = sorted(bpy.data.materials.keys())
    hash_before = export_scene(bpy.context).content_hash()

    assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert bpy.context.scene.hirad.preview_active
    for obj in objects:
        assert len(obj.material_slots) >= 1
        if target == "VERTEX_COLORS":
            assert all(s.material.name == preview.MATERIAL_NAME for s in obj.material_slots)
        else:  # the lightmap of the object, or of the mesh's first user for a shared mesh
            assert all(s.material.get(preview.LIGHTMAP_MARK) is not None
                       for s in obj.material_slots)
    # While the preview shows, the export still reads the user's materials.
    assert export_scene(bpy.context).content_hash() == hash_before
    assert bpy.ops.hirad.bake_vertex_colors() == {"FINISHED"}

    assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert {obj.name: slot_state(obj) for obj in objects} == before
    assert sorted(bpy.data.materials.keys()) == materials_before
    assert not any(obj.hirad.preview_active for obj in objects)
