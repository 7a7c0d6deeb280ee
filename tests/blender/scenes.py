"""Scripted test scenes for the Blender tests (bmesh geometry, node materials, lights)."""

import bmesh
import bpy
import numpy as np

# Face keys of box_room, by the outward normal of bmesh's cube face they come from.
SIDES = {(0, 0, -1): "floor", (0, 0, 1): "ceiling", (-1, 0, 0): "x-", (1, 0, 0): "x+",
         (0, -1, 0): "y-", (0, 1, 0): "y+"}


def link(obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


def diffuse_material(name, color):
    """A Diffuse BSDF material of linear `color` (3,)."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.clear()
    bsdf = nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*color, 1.0)
    output = nodes.new("ShaderNodeOutputMaterial")
    material.node_tree.links.new(bsdf.outputs[0], output.inputs["Surface"])
    return material


def principled_material(name, base, emission=(0.0, 0.0, 0.0), strength=1.0):
    """A Principled BSDF material; emission color x strength is its radiance."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*base, 1.0)
    emission_input = bsdf.inputs.get("Emission Color") or bsdf.inputs["Emission"]
    emission_input.default_value = (*emission, 1.0)
    bsdf.inputs["Emission Strength"].default_value = strength
    return material


def emission_material(name, color, strength):
    """An Emission shader material (radiance color x strength, no reflection)."""
    material = bpy.data.materials.new(name)
    material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.clear()
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (*color, 1.0)
    emission.inputs["Strength"].default_value = strength
    output = nodes.new("ShaderNodeOutputMaterial")
    material.node_tree.links.new(emission.outputs[0], output.inputs["Surface"])
    return material


def box_room(name="Room", size=(2.0, 3.0, 4.0), materials=None, inward=True, subdivide=0):
    """A closed box [0, size] (6 quads, or more with `subdivide` cuts), lit inside (inward).

    materials: {side: Material} for sides 'floor', 'ceiling', 'x-', 'x+', 'y-', 'y+'; one
    slot per entry, in the dict's order; sides left out use the first slot. Returns the
    object; its polygons' material_index is the slot of their side.
    """
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    if subdivide:
        bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=subdivide, use_grid_fill=True)
    for v in bm.verts:
        v.co = [(c + 0.5) * s for c, s in zip(v.co, size)]
    bm.normal_update()
    materials = materials or {}
    order = list(materials)
    for face in bm.faces:
        side = SIDES[tuple(int(round(c)) for c in face.normal)]
        face.material_index = order.index(side) if side in order else 0
    if inward:
        bmesh.ops.reverse_faces(bm, faces=bm.faces[:])
    bm.to_mesh(mesh)
    bm.free()
    for side in order:
        mesh.materials.append(materials[side])
    return link(bpy.data.objects.new(name, mesh))


def grid_plane(name="Plane", size=2.0, cuts=8, material=None):
    """A size x size grid of cuts x cuts quads in z = 0, centred on the origin, facing +Z."""
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=cuts, y_segments=cuts, size=0.5 * size)
    bm.to_mesh(mesh)
    bm.free()
    if material is not None:
        mesh.materials.append(material)
    return link(bpy.data.objects.new(name, mesh))


def area_light(name="Area", shape="SQUARE", size=0.5, size_y=0.5, energy=10.0,
               color=(1.0, 1.0, 1.0), location=(0.0, 0.0, 1.0), rotation=(0.0, 0.0, 0.0)):
    light = bpy.data.lights.new(name, "AREA")
    light.shape, light.size, light.size_y = shape, size, size_y
    light.energy, light.color = energy, color
    obj = bpy.data.objects.new(name, light)
    obj.location, obj.rotation_euler = location, rotation
    return link(obj)


def mesh_polygon_arrays(mesh):
    """(normals (P, 3), material_index (P,), area (P,)) of a mesh's polygons, local space."""
    n = len(mesh.polygons)
    normals = np.empty(n * 3, np.float32)
    mesh.polygons.foreach_get("normal", normals)
    index = np.empty(n, np.int32)
    mesh.polygons.foreach_get("material_index", index)
    area = np.empty(n, np.float32)
    mesh.polygons.foreach_get("area", area)
    return normals.reshape(-1, 3), index, area


def color_attribute_values(mesh, name):
    """(L, 4) float32 values of a color attribute."""
    attribute = mesh.color_attributes[name]
    values = np.empty(len(attribute.data) * 4, np.float32)
    attribute.data.foreach_get("color", values)
    return values.reshape(-1, 4)


def furnace_room(rho=0.5, emission=1.0, size=(2.0, 3.0, 4.0), subdivide=0):
    """A closed box whose every face emits `emission` and reflects `rho` (grey): the exact
    solution is B = E / (1 - rho) everywhere (reference README, "furnace")."""
    material = principled_material("Furnace", (rho, rho, rho), (1.0, 1.0, 1.0), emission)
    return box_room("Room", size, {side: material for side in SIDES.values()},
                    subdivide=subdivide)
