"""The viewport preview: a HiRad material on every slot, and back. This module shows the
vertex colors `hirad_radiosity`; lightmap_preview.py the lightmap images, on the same slots.

Turning the preview on records, per object, each material slot's link and object-level
material (in `obj.hirad.preview_slots`, saved with the file), then links every slot to the
object and puts the preview material there; mesh-level materials are never changed (an
object without slots gets one empty slot, removed again afterwards). Turning it off writes the
recorded values back, so the slots are exactly as before, and removes the preview material
once nothing uses it.
"""

import bpy

from .bake import ATTRIBUTE

MATERIAL_NAME = "HiRad Preview"
SEQUENCE_MARK = "hirad_sequence_of"  # custom property of bake_sequence's materials
LIGHTMAP_MARK = "hirad_lightmap_preview_of"  # custom property of the lightmap preview's


def empty_node_tree(material):
    """(nodes, links) of `material`'s node tree, emptied, for HiRad's own materials."""
    if bpy.app.version < (5, 0, 0):  # 5.0 deprecates use_nodes: materials always use nodes
        material.use_nodes = True
    material.node_tree.nodes.clear()
    return material.node_tree.nodes, material.node_tree.links


def image_emission_nodes(material, image, uv_map: str):
    """Empties `material`'s node tree and makes it UV Map `uv_map` -> Image Texture `image`
    (linear filtering, extended edges) -> Emission (strength 1) -> Material Output, so it
    shows the image's radiance as is; returns the Image Texture node."""
    nodes, links = empty_node_tree(material)
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_map
    texture = nodes.new("ShaderNodeTexImage")
    texture.image = image
    texture.interpolation = "Linear"
    texture.extension = "EXTEND"
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    output = nodes.new("ShaderNodeOutputMaterial")
    uv.location, texture.location = (-700, 0), (-450, 0)
    emission.location, output.location = (-150, 0), (100, 0)
    links.new(uv.outputs["UV"], texture.inputs["Vector"])
    links.new(texture.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return texture


def preview_material():
    """The preview material: Attribute `hirad_radiosity` -> Emission (strength 1) -> Output,
    so Material Preview and renders show the baked radiance as is."""
    material = bpy.data.materials.get(MATERIAL_NAME)
    if material is not None:
        return material
    material = bpy.data.materials.new(MATERIAL_NAME)
    nodes, links = empty_node_tree(material)
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = ATTRIBUTE
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    output = nodes.new("ShaderNodeOutputMaterial")
    attribute.location, emission.location, output.location = (-400, 0), (-150, 0), (100, 0)
    links.new(attribute.outputs["Color"], emission.inputs["Color"])
    links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material


def has_baked_colors(obj) -> bool:
    return obj.type == "MESH" and obj.data is not None and ATTRIBUTE in obj.data.attributes


def apply_preview(obj, material) -> None:
    """Records obj's material slots and shows `material` on all of them."""
    props = obj.hirad
    props.preview_slots.clear()
    props.preview_added_slot = len(obj.material_slots) == 0
    if props.preview_added_slot:
        obj.data.materials.append(None)  # one empty slot to hold the preview
    for slot in obj.material_slots:
        record = props.preview_slots.add()
        record.link = slot.link
        slot.link = "OBJECT"
        record.material = slot.material
        slot.material = material
    props.preview_active = True


def show_material(obj, material) -> None:
    """Shows `material` on all of obj's slots: recording the user's first (apply_preview), or,
    for an object already in a preview, keeping the record it has."""
    if obj.hirad.preview_active:
        for slot in obj.material_slots:
            slot.link = "OBJECT"
            slot.material = material
    else:
        apply_preview(obj, material)


def restore_materials(obj) -> None:
    """Puts obj's recorded slot links and object-level materials back."""
    props = obj.hirad
    for slot, record in zip(obj.material_slots, props.preview_slots):
        slot.link = "OBJECT"
        slot.material = record.material
        slot.link = record.link
    if props.preview_added_slot and len(obj.material_slots) > 0:
        _remove_last_slot(obj)
    props.preview_slots.clear()
    props.preview_added_slot = False
    props.preview_active = False


def _remove_last_slot(obj) -> None:
    """Removes obj's last material slot from the object and its mesh (Mesh.materials.pop()
    leaves the object's slot count behind in Blender 3.4, the operator does not)."""
    active = obj.active_material_index
    obj.active_material_index = len(obj.material_slots) - 1
    with bpy.context.temp_override(object=obj):
        bpy.ops.object.material_slot_remove()
    obj.active_material_index = min(active, max(len(obj.material_slots) - 1, 0))


def set_viewport_colors(context, color_type: str) -> str:
    """Sets the Solid-mode color type of the screen's 3D views; returns the previous one."""
    previous = ""
    screen = context.screen
    for area in screen.areas if screen is not None else ():
        for space in area.spaces:
            if space.type == "VIEW_3D":
                previous = previous or space.shading.color_type
                space.shading.color_type = color_type
    return previous


def set_viewport_shading(context, shading_type: str, only_from: str = "") -> str:
    """Sets the shading type of the screen's 3D views (those in `only_from` alone, if given);
    returns the previous type of the first one changed ('' if none was)."""
    previous = ""
    screen = context.screen
    for area in screen.areas if screen is not None else ():
        for space in area.spaces:
            if space.type == "VIEW_3D" and (not only_from or space.shading.type == only_from):
                previous = previous or space.shading.type
                space.shading.type = shading_type
    return previous


def enable(context) -> int:
    """Preview on for every view-layer object with baked colors; returns how many."""
    material = preview_material()
    count = 0
    for obj in context.view_layer.objects:
        if has_baked_colors(obj) and not obj.hirad.preview_active:
            apply_preview(obj, material)
            count += 1
    if count == 0 and material.users == 0:
        bpy.data.materials.remove(material)
    return count


def disable(context) -> int:
    """Preview off for every object of the file; returns how many were restored."""
    count = 0
    for obj in bpy.data.objects:
        if obj.hirad.preview_active:
            restore_materials(obj)
            count += 1
    material = bpy.data.materials.get(MATERIAL_NAME)
    if material is not None and material.users == 0:
        bpy.data.materials.remove(material)
    # hirad.bake_sequence's per-object image-sequence materials and the lightmap preview's
    for material in [m for m in bpy.data.materials
                     if m.get(SEQUENCE_MARK) is not None or m.get(LIGHTMAP_MARK) is not None]:
        if material.users == 0:
            bpy.data.materials.remove(material)
    return count
