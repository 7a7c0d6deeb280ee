"""Builds the sample scenes of blend_samples/ and saves them next to this script.
Run with Blender (the add-on is enabled from this tree if it is not installed):

    blender -b --factory-startup --python-exit-code 1 -P blend_samples/make_samples.py \
        [-- cornell_box office window_room]

All three are in metres, z up, with Diffuse BSDF materials (HiRad's reflectance is the
Diffuse color; Cycles renders them Lambertian too) and emitting materials as Emission shaders
(radiance W sr^-1 m^-2 = color x strength). Each has a camera and a black world, and opens ready: solved, with the HiRad lightmap
preview on, seen through the camera in Material Preview (open_ready).

- cornell_box.blend: the Cornell box data of scenes/cornell_box.obj (millimetres, y up) scaled
  by 0.001 and turned z up, one object per OBJ group; its ceiling light is an Emission
  material of radiance (17, 12, 4). Painted lights on the back wall: a four-pane window
  stencil (`hirad.is_stencil`, 0.5 mm in front of the wall) and a soft-edged blob painted
  into `hirad.emit_mask` over the wall's UV map `UVMap`, which is affine in world position.
- office.blend: a room with a ceiling panel, a desk and two flat monitors whose screens (an
  inset face of each monitor) are painted with `hirad_emit` (the seed paper's Fig. 2).
- window_room.blend: a room lit through an emitting window pane in its west wall, with a
  dappled sun patch painted into the floor's `hirad.emit_mask` (light through trees). The pane
  is an opening (`hirad.is_opening`) and a Sun lamp shines through it onto the floor; the lamp
  is keyframed over frames 1-240 (an afternoon: frame 1 is the still position, frame 240
  near sunset) for `hirad.bake_sequence` and bench/bench_sequence.py.

The masks are 8-bit images of colorspace Non-Color (their pixels are linear coverage x color
as stored), packed into the .blend. Everything is deterministic: the same script gives the
same scenes.
"""

import math
import os
import sys

import bmesh
import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tools"))
import cycles_reference  # noqa: E402  (tools/: the Cycles reference settings)

CORNELL_OBJ = os.path.join(ROOT, "scenes", "cornell_box.obj")

# Cornell box: millimetres, y up -> metres, z up, x mirrored about the box's centre so that the
# red wall stays on the left seen from the open front: (x, y, z) -> (0.278 - x, z, y) / 1000,
# a proper rotation (determinant +1), so every face keeps its lit side.
MM = 0.001
CORNELL_CENTRE_X = 278.0
BACK_WALL_Y = 0.5592  # m, the back wall's plane after the transform
STENCIL_GAP = 0.0005  # m in front of the back wall (stencils light surfaces within 1 mm)

# The Cornell window: 2 x 2 panes, x in [-0.22, -0.04] m, z in [0.17, 0.41] m, mullions 12 mm.
WINDOW_X = (-0.22, -0.04)
WINDOW_Z = (0.17, 0.41)
WINDOW_MULLION = 0.012
WINDOW_COLOR = (0.85, 0.92, 1.0)
WINDOW_STRENGTH = 6.0
# The Cornell blob: centre (x, z) m, radius and soft edge width (m), color, strength.
BLOB_CENTRE = (0.12, 0.30)
BLOB_RADIUS = 0.07
BLOB_EDGE = 0.03
BLOB_COLOR = (1.0, 0.6, 0.3)
BLOB_STRENGTH = 4.0
MASK_SIZE = 256
SUN_STRENGTH = 6.0  # window_room: the sun patch's radiance per unit of mask
# window_room's Sun lamp: an afternoon sun from the west-south-west (azimuth 250 deg from +y =
# north, clockwise; elevation 35 deg) through the west window onto the floor; strength W/m^2
# (irradiance on a surface facing it), angular diameter the real sun's 0.53 deg.
SUN_LAMP_AZIMUTH, SUN_LAMP_ELEVATION = 250.0, 35.0
SUN_LAMP_STRENGTH = 20.0
SUN_LAMP_COLOR = (1.0, 0.95, 0.85)
SUN_LAMP_ANGLE = math.radians(0.53)
# window_room's afternoon (bench/bench_sequence.py, hirad.bake_sequence): the Sun lamp
# keyframed over frames 1-240 from the position above (frame 1, so frame 1 is the still sample)
# on a straight path in azimuth and elevation to near sunset, one key every 12 frames.
SUN_DAY_FRAMES = 240
SUN_DAY_END = (295.0, 6.0)  # azimuth, elevation (degrees) at the last frame
SUN_DAY_KEY_EVERY = 12
SCREEN_GLOW = (0.75, 0.85, 1.0)  # office: the screens' paint, linear
SCREEN_STRENGTH = 8.0

SAMPLES = ("cornell_box", "office", "window_room")


# --- the add-on ----------------------------------------------------------------------------


def ensure_addon():
    """Enables HiRad (installed, or this tree's addon/ through cli.ensure_addon)."""
    sys.path.insert(0, os.path.join(ROOT, "addon"))
    try:
        import cli  # addon/cli.py, run as a plain module here
    finally:
        sys.path.pop(0)
    return cli.ensure_addon()


# --- building blocks -----------------------------------------------------------------------


def reset():
    """An empty file: no objects, materials, images (factory settings, empty)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ensure_addon()


def link(obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


def node_material(name):
    """A new material with an empty node tree: (material, nodes, links)."""
    material = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # 5.0 deprecates use_nodes: materials always use nodes
        material.use_nodes = True
    material.node_tree.nodes.clear()
    return material, material.node_tree.nodes, material.node_tree.links


def diffuse_material(name, color):
    """Diffuse BSDF of linear reflectance `color` (3,), viewport color alike."""
    material, nodes, links = node_material(name)
    bsdf = nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*color, 1.0)
    output = nodes.new("ShaderNodeOutputMaterial")
    bsdf.location, output.location = (-200, 0), (100, 0)
    links.new(bsdf.outputs[0], output.inputs["Surface"])
    material.diffuse_color = (*color, 1.0)
    return material


def emission_material(name, color, strength):
    """Emission shader: radiance color x strength (W sr^-1 m^-2), reflects nothing."""
    material, nodes, links = node_material(name)
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (*color, 1.0)
    emission.inputs["Strength"].default_value = strength
    output = nodes.new("ShaderNodeOutputMaterial")
    emission.location, output.location = (-200, 0), (100, 0)
    links.new(emission.outputs[0], output.inputs["Surface"])
    material.diffuse_color = (*[min(c, 1.0) for c in color], 1.0)
    return material


def mesh_object(name, vertices, faces, materials=(), material_index=None):
    """A mesh object from world vertices (V, 3) and polygons (lists of vertex indices,
    counter-clockwise seen from the lit side)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in vertices], [], [tuple(f) for f in faces])
    mesh.validate()
    for material in materials:
        mesh.materials.append(material)
    if material_index is not None:
        mesh.polygons.foreach_set("material_index", np.asarray(material_index, np.int32))
    mesh.update()
    return link(bpy.data.objects.new(name, mesh))


def box_faces(lo, hi, inward=False):
    """(8 corners, 6 quads) of the axis-aligned box [lo, hi]; quads face out (in if inward).
    Face order: -x, +x, -y, +y, -z (bottom), +z (top)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    f = [(0, 4, 7, 3), (1, 2, 6, 5), (0, 1, 5, 4), (3, 7, 6, 2), (0, 3, 2, 1), (4, 5, 6, 7)]
    if inward:
        f = [tuple(reversed(q)) for q in f]
    return v, f


def add_uv_map(obj, uv, name="UVMap"):
    """A UV map of obj holding `uv` (L, 2) per loop."""
    layer = obj.data.uv_layers.new(name=name)
    layer.data.foreach_set("uv", np.asarray(uv, np.float32).ravel())
    return layer


def planar_uvs(obj, axes, lo, hi):
    """(L, 2) UVs of obj's loops, affine in world position: u, v = (p[axes] - lo) / (hi - lo).
    An affine map gives the same mask on a face whatever triangulation reads it."""
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    loop_vertex = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loop_vertex)
    world = co.reshape(-1, 3)[loop_vertex] @ np.array(obj.matrix_world)[:3, :3].T
    world += np.array(obj.matrix_world)[:3, 3]
    return (world[:, list(axes)] - np.asarray(lo)) / (np.asarray(hi) - np.asarray(lo))


def mask_image(name, rgb):
    """A packed 8-bit Non-Color image of `rgb` (H, W, 3) in [0, 1], row 0 = v = 0 (Blender's
    pixel order); its stored values are the linear mask. Returns the image."""
    height, width = rgb.shape[:2]
    image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=False)
    image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((height, width, 4), np.float32)
    rgba[..., :3] = np.clip(np.round(rgb * 255.0) / 255.0, 0.0, 1.0)
    image.pixels.foreach_set(rgba.ravel())
    image.file_format = "PNG"
    image.pack()
    return image


def paint_faces(obj, polygons, color, name="hirad_emit"):
    """The paint attribute `hirad_emit` (FLOAT_COLOR, CORNER): `color` (3,) linear on the
    loops of `polygons`, black elsewhere."""
    mesh = obj.data
    attribute = mesh.color_attributes.new(name, "FLOAT_COLOR", "CORNER")
    rgba = np.zeros((len(mesh.loops), 4), np.float32)
    rgba[:, 3] = 1.0
    for index in polygons:
        polygon = mesh.polygons[index]
        rgba[polygon.loop_start:polygon.loop_start + polygon.loop_total, :3] = color
    attribute.data.foreach_set("color", rgba.ravel())
    mesh.color_attributes.active_color = attribute
    return attribute


def stencil_object(name, quads, color, strength):
    """A flat stencil mesh (`hirad.is_stencil`): not exported as geometry, not rendered."""
    vertices, faces = [], []
    for quad in quads:
        faces.append(tuple(range(len(vertices), len(vertices) + len(quad))))
        vertices.extend(quad)
    obj = mesh_object(name, vertices, faces)
    obj.hirad.is_stencil = True
    obj.hirad.stencil_color = color
    obj.hirad.stencil_strength = strength
    obj.hide_render = True
    obj.display_type = "WIRE"
    return obj


def camera(location, rotation_degrees, lens=35.0, sensor=25.0):
    data = bpy.data.cameras.new("Camera")
    data.lens, data.sensor_width = lens, sensor
    obj = link(bpy.data.objects.new("Camera", data))
    obj.location = location
    obj.rotation_euler = [math.radians(a) for a in rotation_degrees]
    bpy.context.scene.camera = obj
    return obj


def sun_direction(azimuth, elevation):
    """(3,) unit vector toward a sun at azimuth (degrees clockwise from +y, north) and
    elevation (degrees above the horizon), x east, z up."""
    a, e = math.radians(azimuth), math.radians(elevation)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def sun_lamp(name, direction, strength, color, angle):
    """A Sun lamp whose +Z points toward the sun (it shines along its -Z)."""
    from mathutils import Vector

    data = bpy.data.lights.new(name, "SUN")
    data.energy, data.color, data.angle = strength, color, angle
    obj = link(bpy.data.objects.new(name, data))
    obj.rotation_euler = Vector(direction).to_track_quat("Z", "Y").to_euler()
    obj.location = (2.5, 2.0, 4.0)
    return obj


def keyframe_sun_day(obj, start, end, frames, every):
    """Keys obj's rotation (a Sun lamp's +Z toward the sun) from (azimuth, elevation) `start`
    at frame 1 to `end` at frame `frames`, linear in both angles, one key every `every` frames;
    each Euler continues the previous one (no 360-degree jumps between keys). Sets the scene's
    frame range to 1..frames."""
    from mathutils import Vector

    previous = None
    for frame in sorted(set(range(1, frames + 1, every)) | {frames}):
        t = (frame - 1) / (frames - 1)
        azimuth = start[0] + t * (end[0] - start[0])
        elevation = start[1] + t * (end[1] - start[1])
        quat = Vector(sun_direction(azimuth, elevation)).to_track_quat("Z", "Y")
        euler = quat.to_euler("XYZ") if previous is None else quat.to_euler("XYZ", previous)
        obj.rotation_euler = euler
        obj.keyframe_insert("rotation_euler", frame=frame)
        previous = euler
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    scene.frame_set(1)


def render_settings(resolution=(320, 320)):
    """Cycles CPU, a black world, small resolution; the settings of the Cycles reference
    (README, "Cycles as a reference"): no denoiser, no clamping, many diffuse bounces."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 64
    scene.cycles.use_denoising = False
    scene.cycles.sample_clamp_direct = scene.cycles.sample_clamp_indirect = 0.0
    scene.cycles.diffuse_bounces = 32
    scene.cycles.max_bounces = 32
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    cycles_reference.black_world(scene)


def open_ready():
    """The file opens showing its light: solved once at its settings, the HiRad lightmap
    preview on (its images packed into the file, so they show before any solve), every 3D
    view looking through the camera in Material Preview with the sidebar open; the add-on
    turns the sidebar to its HiRad tab when the file opens (scene["hirad_sidebar"],
    blender/handlers.py; Blender 4.1+, whose regions let a script pick their tab)."""
    from hirad.blender import lightmap_preview, lightmaps

    scene = bpy.context.scene
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    for item in lightmap_preview.kept().objects:
        image = lightmaps.find_lightmap_image(item.name)
        image.file_format = "OPEN_EXR"
        image.pack()
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == "VIEW_3D":
                    space.shading.type = "MATERIAL"
                    space.region_3d.view_perspective = "CAMERA"
                    space.show_region_ui = True
    scene["hirad_sidebar"] = True


def save(name):
    open_ready()
    path = os.path.join(HERE, f"{name}.blend")
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backup next to it
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, check_existing=False)
    print(f"make_samples.py: wrote {path} ({os.path.getsize(path):,} bytes)")
    return path


def soft_disc(u, v, centre, radius, edge):
    """Coverage in [0, 1] of a disc with a smoothstep rim of width `edge` (same units)."""
    r = np.hypot(u - centre[0], v - centre[1])
    t = np.clip((radius + 0.5 * edge - r) / edge, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# --- the Cornell box ------------------------------------------------------------------------


def read_obj(path):
    """OBJ groups and MTL materials: ([(name, material per face, faces)], vertices (V, 3) mm,
    {material: (Kd, Ke)})."""
    vertices, groups, current, material = [], [], None, None
    materials, mtl_name = {}, None
    with open(path) as f:
        lines = f.read().splitlines()
    for line in lines:
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "mtllib":
            with open(os.path.join(os.path.dirname(path), parts[1])) as m:
                for mline in m.read().splitlines():
                    words = mline.split()
                    if words and words[0] == "newmtl":
                        mtl_name = words[1]
                        materials[mtl_name] = [None, (0.0, 0.0, 0.0)]
                    elif words and words[0] in ("Kd", "Ke"):
                        materials[mtl_name][words[0] == "Ke"] = tuple(map(float, words[1:4]))
        elif parts[0] == "o":
            current = (parts[1], [], [])
            groups.append(current)
        elif parts[0] == "usemtl":
            material = parts[1]
        elif parts[0] == "v":
            vertices.append(tuple(map(float, parts[1:4])))
        elif parts[0] == "f":
            current[1].append(material)
            current[2].append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    return groups, np.array(vertices), {k: tuple(v) for k, v in materials.items()}


def cornell_to_blender(points_mm):
    """(N, 3) Cornell millimetres, y up -> (N, 3) metres, z up (a proper rotation)."""
    p = np.asarray(points_mm, float)
    return np.stack([CORNELL_CENTRE_X - p[:, 0], p[:, 2], p[:, 1]], axis=1) * MM


def window_quads():
    """The four panes of the Cornell window, 0.5 mm in front of the back wall, facing the
    room (-y); (4, 4, 3) metres."""
    (x0, x1), (z0, z1), gap = WINDOW_X, WINDOW_Z, WINDOW_MULLION
    xm, zm = 0.5 * (x0 + x1), 0.5 * (z0 + z1)
    y = BACK_WALL_Y - STENCIL_GAP
    quads = []
    for xa, xb in ((x0, xm - 0.5 * gap), (xm + 0.5 * gap, x1)):
        for za, zb in ((z0, zm - 0.5 * gap), (zm + 0.5 * gap, z1)):
            quads.append([(xa, y, za), (xb, y, za), (xb, y, zb), (xa, y, zb)])
    return np.array(quads)


def window_area():
    """m^2: the four panes' total area (the window light's extent, analytic)."""
    (x0, x1), (z0, z1), gap = WINDOW_X, WINDOW_Z, WINDOW_MULLION
    return (x1 - x0 - gap) * (z1 - z0 - gap)


def blob_mask(size=MASK_SIZE, lo=(-0.278, 0.0), hi=(0.278, 0.5488)):
    """(size, size, 3) the Cornell blob over the back wall's UV square [lo, hi] (x, z) m,
    texel centres, row 0 = z lo."""
    t = (np.arange(size) + 0.5) / size
    x = lo[0] + t * (hi[0] - lo[0])
    z = lo[1] + t * (hi[1] - lo[1])
    cover = soft_disc(x[None, :], z[:, None], BLOB_CENTRE, BLOB_RADIUS, BLOB_EDGE)
    return cover[..., None] * np.asarray(BLOB_COLOR)


def make_cornell_box():
    reset()
    groups, vertices_mm, table = read_obj(CORNELL_OBJ)
    materials = {}
    for name, (kd, ke) in table.items():
        if max(ke) > 0:
            peak = max(ke)
            materials[name] = emission_material(f"cornell_{name}",
                                                tuple(c / peak for c in ke), peak)
        else:
            materials[name] = diffuse_material(f"cornell_{name}", kd)
    objects = {}
    for name, face_materials, faces in groups:
        used = sorted(set(face_materials), key=face_materials.index)
        index = sorted(set(i for face in faces for i in face))
        remap = {old: new for new, old in enumerate(index)}
        obj = mesh_object(name, cornell_to_blender(vertices_mm[index]),
                          [[remap[i] for i in face] for face in faces],
                          [materials[m] for m in used],
                          [used.index(m) for m in face_materials])
        objects[name] = obj
    back = objects["back_wall"]
    lo, hi = (-0.278, 0.0), (0.278, 0.5488)
    add_uv_map(back, planar_uvs(back, (0, 2), lo, hi))
    back.hirad.emit_mask = mask_image("cornell_blob", blob_mask(MASK_SIZE, lo, hi))
    back.hirad.emit_uv_map = "UVMap"
    back.hirad.emit_strength = BLOB_STRENGTH
    stencil_object("window_stencil", window_quads(), WINDOW_COLOR, WINDOW_STRENGTH)
    # The Cornell camera (278, 273, -800) mm looking +z, 35 mm lens on a 25 mm film.
    camera(cornell_to_blender([[278.0, 273.0, -800.0]])[0], (90.0, 0.0, 0.0))
    render_settings()
    return save("cornell_box")


# --- the office -------------------------------------------------------------------------------


def monitor(name, centre, yaw_degrees, materials, screen_color, strength):
    """A flat monitor (0.56 x 0.03 x 0.34 m on a stand) at `centre` (x, y, desk height),
    turned by yaw about z; its screen is an inset face of the front (-y before the turn),
    painted with `hirad_emit`."""
    bm = bmesh.new()
    width, depth, height, lift = 0.56, 0.03, 0.34, 0.14
    v, f = box_faces((-0.5 * width, -0.5 * depth, lift), (0.5 * width, 0.5 * depth,
                                                           lift + height))
    verts = [bm.verts.new(p) for p in v]
    faces = [bm.faces.new([verts[i] for i in q]) for q in f]
    front = faces[2]  # -y
    bm.normal_update()  # the inset moves corners along the face's plane, from its normal
    result = bmesh.ops.inset_individual(bm, faces=[front], thickness=0.015)
    for face in faces + result["faces"]:
        face.material_index = 0
    front.material_index = 1  # the screen (the inset face keeps the original face)
    # Faces that would touch another face (stand top and bottom, foot bottom) are left out.
    stand_v, stand_f = box_faces((-0.03, -0.012, 0.012), (0.03, 0.012, lift))
    foot_v, foot_f = box_faces((-0.11, -0.09, 0.0), (0.11, 0.09, 0.012))
    for v2, f2 in ((stand_v, stand_f[:4]), (foot_v, foot_f[:4] + foot_f[5:])):
        vs = [bm.verts.new(p) for p in v2]
        for q in f2:
            bm.faces.new([vs[i] for i in q]).material_index = 0
    bm.normal_update()
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for material in materials:
        mesh.materials.append(material)
    obj = link(bpy.data.objects.new(name, mesh))
    obj.location = centre
    obj.rotation_euler = (0.0, 0.0, math.radians(yaw_degrees))
    screen = [p.index for p in mesh.polygons if p.material_index == 1]
    paint_faces(obj, screen, screen_color)
    obj.hirad.emit_strength = strength
    return obj


def make_office():
    reset()
    wall = diffuse_material("office_wall", (0.7, 0.68, 0.62))
    floor = diffuse_material("office_floor", (0.35, 0.25, 0.18))
    ceiling = diffuse_material("office_ceiling", (0.8, 0.8, 0.8))
    lamp = emission_material("office_lamp", (1.0, 0.95, 0.85), 2.5)
    wood = diffuse_material("office_desk", (0.55, 0.38, 0.22))
    case = diffuse_material("office_monitor", (0.08, 0.08, 0.09))
    screen = diffuse_material("office_screen", (0.04, 0.05, 0.06))
    size = (4.0, 3.0, 2.6)
    v, f = box_faces((0.0, 0.0, 0.0), size, inward=True)
    mesh_object("room", v, f, [wall, floor, ceiling], [0, 0, 0, 0, 1, 2])
    # A ceiling panel 0.6 x 0.6 m, 1 cm below the ceiling, facing down.
    z = size[2] - 0.01
    panel = [(1.7, 1.2, z), (1.7, 1.8, z), (2.3, 1.8, z), (2.3, 1.2, z)]
    mesh_object("ceiling_panel", panel, [(0, 1, 2, 3)], [lamp])
    # The desk against the back wall (y = 3): a top and two side panels.
    top_v, top_f = box_faces((1.2, 2.1, 0.72), (2.8, 2.9, 0.76))
    left_v, left_f = box_faces((1.22, 2.12, 0.0), (1.26, 2.88, 0.72))
    right_v, right_f = box_faces((2.74, 2.12, 0.0), (2.78, 2.88, 0.72))
    verts, faces = [], []
    # The panels' tops touch the top and their bottoms the floor: left out.
    for bv, bf in ((top_v, top_f), (left_v, left_f[:4]), (right_v, right_f[:4])):
        faces += [tuple(i + len(verts) for i in q) for q in bf]
        verts += bv
    mesh_object("desk", verts, faces, [wood])
    for name, x, yaw in (("monitor_left", 1.68, 12.0), ("monitor_right", 2.32, -12.0)):
        monitor(name, (x, 2.55, 0.76), yaw, [case, screen], SCREEN_GLOW, SCREEN_STRENGTH)
    camera((2.0, 0.25, 1.55), (75.0, 0.0, 0.0), lens=24.0, sensor=36.0)
    render_settings((320, 240))
    return save("office")


# --- the window room --------------------------------------------------------------------------


def dapple_mask(size, room_xy, seed=7):
    """(size, size, 3) a sun patch through a window, broken up by leaves, over the floor's UV
    square (x, y) in [0, room_xy]: a skewed parallelogram (the window's image on the floor)
    times a blurred field of random discs (light through foliage)."""
    rng = np.random.default_rng(seed)
    t = (np.arange(size) + 0.5) / size
    x, y = t[None, :] * room_xy[0], t[:, None] * room_xy[1]
    # The window (y in [1.3, 2.7]) projected by a low sun from the west-south-west.
    s = (x - 0.2) / 1.6  # 0 at the wall, 1 at the far end of the patch
    y_lo, y_hi = 1.3 - 0.35 * s, 2.7 - 0.35 * s
    edge = 0.06
    inside = (np.clip(s / 0.05, 0, 1) * np.clip((1 - s) / 0.05, 0, 1)
              * np.clip((y - y_lo) / edge, 0, 1) * np.clip((y_hi - y) / edge, 0, 1))
    leaves = np.zeros((size, size))
    for _ in range(70):
        cx, cy = rng.uniform(0.1, 2.0), rng.uniform(0.7, 2.9)
        leaves = np.maximum(leaves, soft_disc(x, y, (cx, cy), rng.uniform(0.05, 0.14), 0.05))
    cover = inside * (0.15 + 0.85 * leaves)
    return cover[..., None] * np.array([1.0, 0.88, 0.66])


def make_window_room():
    reset()
    wall = diffuse_material("room_wall", (0.75, 0.73, 0.7))
    floor = diffuse_material("room_floor", (0.5, 0.42, 0.32))
    ceiling = diffuse_material("room_ceiling", (0.8, 0.8, 0.8))
    sky = emission_material("room_sky", (0.7, 0.82, 1.0), 2.0)
    cabinet = diffuse_material("room_cabinet", (0.3, 0.45, 0.55))
    sx, sy, sz = 5.0, 4.0, 2.7
    # The room without its west wall (x = 0) and floor, faces inward; the floor is its own
    # object so that its mask's UV map covers it alone.
    v, f = box_faces((0.0, 0.0, 0.0), (sx, sy, sz), inward=True)
    mesh_object("room", v, f[1:4] + f[5:], [wall, ceiling], [0, 0, 0, 1])
    floor_obj = mesh_object("floor", [v[i] for i in f[4]], [(0, 1, 2, 3)], [floor])
    # The west wall around the window hole y in [1.3, 2.7], z in [0.8, 2.2], facing +x.
    ys, zs = (0.0, 1.3, 2.7, sy), (0.0, 0.8, 2.2, sz)
    verts = [(0.0, y, z) for z in zs for y in ys]
    quads = []
    for j in range(3):
        for i in range(3):
            if (i, j) == (1, 1):
                continue
            a = 4 * j + i
            quads.append((a, a + 1, a + 5, a + 4))  # counter-clockwise seen from +x
    mesh_object("west_wall", verts, quads, [wall])
    pane = [verts[5], verts[6], verts[10], verts[9]]
    # The pane fills the hole: an opening (the sun passes through it) that emits sky light;
    # it casts no shadow in Cycles either (Object > Visibility > Ray Visibility > Shadow).
    window = mesh_object("window", pane, [(0, 1, 2, 3)], [sky])
    window.hirad.is_opening = True
    window.visible_shadow = False
    sun = sun_lamp("Sun", sun_direction(SUN_LAMP_AZIMUTH, SUN_LAMP_ELEVATION),
                   SUN_LAMP_STRENGTH, SUN_LAMP_COLOR, SUN_LAMP_ANGLE)
    keyframe_sun_day(sun, (SUN_LAMP_AZIMUTH, SUN_LAMP_ELEVATION), SUN_DAY_END, SUN_DAY_FRAMES,
                     SUN_DAY_KEY_EVERY)
    v, f = box_faces((3.6, 0.3, 0.0), (4.6, 0.8, 1.1))
    mesh_object("cabinet", v, f[:4] + f[5:], [cabinet])  # no bottom: it stands on the floor
    add_uv_map(floor_obj, planar_uvs(floor_obj, (0, 1), (0.0, 0.0), (sx, sy)))
    floor_obj.hirad.emit_mask = mask_image("window_room_sun", dapple_mask(MASK_SIZE, (sx, sy)))
    floor_obj.hirad.emit_uv_map = "UVMap"
    floor_obj.hirad.emit_strength = SUN_STRENGTH
    camera((4.7, 3.7, 1.7), (72.0, 0.0, 128.0), lens=20.0, sensor=36.0)
    render_settings((320, 240))
    return save("window_room")


BUILDERS = {"cornell_box": make_cornell_box, "office": make_office,
            "window_room": make_window_room}


def main(argv):
    names = argv or list(SAMPLES)
    unknown = [n for n in names if n not in BUILDERS]
    if unknown:
        raise SystemExit(f"make_samples.py: unknown sample(s) {unknown}; known: {SAMPLES}")
    for name in names:
        BUILDERS[name]()


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
