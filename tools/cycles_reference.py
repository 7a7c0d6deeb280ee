"""Cycles as the reference for HiRad (used by tools/make_validation.py, which bakes the stored
references of tests/blender/test_validation.py, and by tools/demo_blender.py). Runs inside
Blender.

What a radiosity solution is compared with (reference README, "Cycles as a reference"):
a Cycles bake of type DIFFUSE with pass_filter {'DIRECT', 'INDIRECT', 'COLOR'} is the
reflected radiance B - E (W sr^-1 m^-2) of Lambertian surfaces, given Diffuse BSDF
materials, a black world, no denoiser, no adaptive sampling, no clamping and enough diffuse
bounces; mesh emitters are made one-sided (strength x (1 - Backfacing)), as radiosity
patches are.

The points: `ProbeGrid` covers every exported face of a HiRad solution with its own n x n
grid of vertices (bilinear over a quad, barycentric over the triangles of a fan otherwise),
one mesh object whose faces carry the materials of the faces they cover. The originals are
hidden from the render while Cycles bakes the probe's vertices (a POINT color attribute),
so light travels over exactly the solver's surfaces and each baked vertex has a known solver
face. Border vertices sit on edges, where the two sides meet; `interior` marks the others.
"""

import bpy
import numpy as np

REFERENCE_BOUNCES = 32


def reference_settings(scene, samples, seed=0):
    """Cycles settings of the reference bake: CPU, `samples` per point, seed, no denoiser,
    no adaptive sampling, no clamping, REFERENCE_BOUNCES diffuse bounces, a black world."""
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.samples = int(samples)
    cycles.seed = int(seed)
    cycles.use_denoising = False
    cycles.use_adaptive_sampling = False
    cycles.sample_clamp_direct = cycles.sample_clamp_indirect = 0.0
    cycles.diffuse_bounces = REFERENCE_BOUNCES
    cycles.max_bounces = max(cycles.max_bounces, REFERENCE_BOUNCES)
    cycles.glossy_bounces = cycles.transmission_bounces = 0
    cycles.transparent_max_bounces = 0
    cycles.caustics_reflective = cycles.caustics_refractive = False
    black_world(scene)


def black_world(scene):
    """Makes the scene's world (or a new one) black: no light comes from outside."""
    world = scene.world or bpy.data.worlds.new("Black")
    world.color = (0.0, 0.0, 0.0)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = False
    elif world.node_tree is not None:  # 5.0: worlds always use nodes
        for node in world.node_tree.nodes:
            if node.type == "BACKGROUND":
                node.inputs["Strength"].default_value = 0.0
    scene.world = world


def make_emission_one_sided(materials):
    """Multiplies the Strength of every Emission node of `materials` by (1 - Backfacing),
    so the surface emits from its front only (Cycles' mesh emitters are two-sided).
    Changes the given materials in place (use on copies, or on a scene about to be thrown
    away); returns how many nodes changed."""
    changed = 0
    for material in materials:
        if material is None or material.node_tree is None:
            continue
        tree = material.node_tree
        for node in list(tree.nodes):
            if node.type != "EMISSION" or node.inputs["Strength"].is_linked:
                continue
            strength = node.inputs["Strength"].default_value
            geometry = tree.nodes.new("ShaderNodeNewGeometry")
            front = tree.nodes.new("ShaderNodeMath")
            front.operation = "SUBTRACT"
            front.inputs[0].default_value = 1.0
            tree.links.new(geometry.outputs["Backfacing"], front.inputs[1])
            scale = tree.nodes.new("ShaderNodeMath")
            scale.operation = "MULTIPLY"
            scale.inputs[1].default_value = strength
            tree.links.new(front.outputs[0], scale.inputs[0])
            tree.links.new(scale.outputs[0], node.inputs["Strength"])
            changed += 1
    return changed


def _face_grid(corners, n):
    """Grid points over one face: (points (G, D), quads (Q, 4) local indices, border (G,)
    bool). corners (k, D): the face's corners in order, positions and any attribute to
    interpolate alike (UVs). A quad gets the (n + 1)^2 bilinear grid; any other polygon the
    barycentric grid of each fan triangle (0, k, k + 1), n cuts per side, its quads being
    split triangles. Quads and triangles keep the face's winding."""
    corners = np.asarray(corners, float)
    if len(corners) == 4:
        t = np.linspace(0.0, 1.0, n + 1)
        s, r = np.meshgrid(t, t)  # s along edge 0-1, r along edge 0-3
        s, r = s.ravel()[:, None], r.ravel()[:, None]
        c0, c1, c2, c3 = corners
        points = (1 - s) * (1 - r) * c0 + s * (1 - r) * c1 + s * r * c2 + (1 - s) * r * c3
        i, j = np.meshgrid(np.arange(n), np.arange(n))
        a = (j * (n + 1) + i).ravel()
        quads = np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1)
        border = ((s == 0) | (s == 1) | (r == 0) | (r == 1)).ravel()
        return points, quads, border
    points, quads, border = [], [], []
    for k in range(1, len(corners) - 1):
        tri = corners[[0, k, k + 1]]
        base = sum(len(p) for p in points)
        index, local = {}, []
        for a in range(n + 1):
            for b in range(n + 1 - a):
                index[a, b] = base + len(local)
                local.append(tri[0] + a / n * (tri[1] - tri[0]) + b / n * (tri[2] - tri[0]))
                # Inner fan edges are borders too (two triangles meet there).
                border.append(a == 0 or b == 0 or a + b == n)
        for a in range(n):
            for b in range(n - a):
                quads.append((index[a, b], index[a + 1, b], index[a, b + 1], index[a, b + 1]))
                if a + b < n - 1:
                    quads.append((index[a + 1, b], index[a + 1, b + 1], index[a, b + 1],
                                  index[a, b + 1]))
        points.append(np.array(local))
    return np.concatenate(points), np.array(quads), np.array(border)


def face_grid_points(exported, n=8):
    """Sample points over the faces of an exported scene, for comparing solutions:
    (face_id (P,) int64, points (P, 3) world, weight (P,) float), the interior vertices of
    each face's n x n grid (see _face_grid), each weighted by its face's area / their count.
    Area lights and degenerate faces hold no point."""
    from hirad.core import scene_data

    offsets = exported.corner_offsets
    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    face_ids, points, weights = [], [], []
    for face in range(exported.num_faces):
        if exported.sources[int(exported.face_chunk[face])].kind == "AREA_LIGHT" \
                or areas[face] <= 0.0:
            continue
        corners = exported.vertices[exported.face_indices[offsets[face]:offsets[face + 1]]]
        grid, _, border = _face_grid(corners, n)
        inner = grid[~border]
        face_ids.append(np.full(len(inner), face, np.int64))
        points.append(inner)
        weights.append(np.full(len(inner), areas[face] / max(len(inner), 1)))
    return np.concatenate(face_ids), np.concatenate(points), np.concatenate(weights)


class ProbeGrid:
    """Probe vertices over the faces of a solve, baked by Cycles (see the module docstring).

    result: the add-on's SolveResult (session.SESSION.result); n: grid cuts per face side,
        one for all faces or (F,) one per exported face (grid_cuts: by the face's size).
    uv_map: name of a UV map to carry over (interpolated like the positions) from the objects
        that have it, so materials that read it (a mask's Image Texture) work on the probe.
    color: name of a color attribute to carry over alike (a POINT FLOAT_COLOR attribute of
        the probe), so materials that read it (painted `hirad_emit`) work on the probe.
    keep: objects that stay visible to Cycles while it bakes (e.g. add_painted_lights'
        stencil copies, or an opening that must cast no shadow); every other mesh but the
        probe is hidden. The faces of a kept object the solution has get no probe points.
    After construction: obj (the probe mesh object, linked to the scene), face_id (P,) int64
    solver face of each vertex, points (P, 3) world (scene units), interior (P,) bool,
    weight (P,) float: the face's area / its interior vertex count on interior vertices, 0
    on border ones (area-weighted sums over the surfaces), uv (P, 2) (zeros without uv_map).
    """

    def __init__(self, result, n=8, name="hirad_probe", uv_map="", keep=(), color=""):
        from hirad.core import scene_data

        exported = result.exported
        offsets = exported.corner_offsets
        areas = scene_data.face_areas(exported.vertices, exported.face_sizes,
                                      exported.face_indices)
        kept = {obj.name for obj in keep}
        cuts = np.broadcast_to(np.asarray(n, np.int64), (exported.num_faces,))
        vertices, uvs, faces, face_ids, border, material_of_face = [], [], [], [], [], []
        colors = []
        materials = []
        for face in range(exported.num_faces):
            chunk = int(exported.face_chunk[face])
            source = exported.sources[chunk]
            if source.kind == "AREA_LIGHT" or areas[face] <= 0.0 or source.name in kept:
                continue  # Blender lights stay lights; degenerate faces hold no point
            c0, c1 = offsets[face], offsets[face + 1]
            corners = np.zeros((c1 - c0, 8))
            corners[:, :3] = exported.vertices[exported.face_indices[c0:c1]]
            corners[:, 3:5] = _corner_uvs(source, exported.corner_loop[c0:c1], uv_map)
            corners[:, 5:] = _corner_colors(source, exported.corner_loop[c0:c1], color)
            points, quads, edge = _face_grid(corners, int(cuts[face]))
            base = sum(len(v) for v in vertices)
            vertices.append(points[:, :3])
            uvs.append(points[:, 3:5])
            colors.append(points[:, 5:])
            faces.extend((quads + base).tolist())
            face_ids.append(np.full(len(points), face, np.int64))
            border.append(edge)
            material = _source_material(source, int(exported.face_polygon[face]))
            if material not in materials:
                materials.append(material)
            material_of_face.extend([materials.index(material)] * len(quads))
        self.points = np.concatenate(vertices)
        self.uv = np.concatenate(uvs)
        self.color = np.concatenate(colors)
        self.face_id = np.concatenate(face_ids)
        self.interior = ~np.concatenate(border)
        counts = np.bincount(self.face_id, self.interior, minlength=exported.num_faces)
        self.weight = np.where(self.interior,
                               areas[self.face_id] / np.maximum(counts[self.face_id], 1), 0.0)
        mesh = bpy.data.meshes.new(name)
        polygons = [_dedupe(q) for q in faces]
        mesh.from_pydata(self.points.tolist(), [], polygons)
        for material in materials:
            mesh.materials.append(material)
        mesh.polygons.foreach_set("material_index", np.array(material_of_face, np.int32))
        if uv_map:
            loop_vertex = np.concatenate([np.asarray(p, np.int64) for p in polygons])
            layer = mesh.uv_layers.new(name=uv_map)
            layer.data.foreach_set("uv", self.uv[loop_vertex].astype(np.float32).ravel())
        if color:
            rgba = np.ones((len(self.points), 4), np.float32)
            rgba[:, :3] = self.color
            mesh.color_attributes.new(color, "FLOAT_COLOR", "POINT").data.foreach_set(
                "color", rgba.ravel())
        mesh.update()
        self.obj = bpy.data.objects.new(name, mesh)
        if hasattr(self.obj, "hirad"):
            self.obj.hirad.exclude = True  # never part of a HiRad export
        bpy.context.scene.collection.objects.link(self.obj)
        self.hidden = [obj for obj in bpy.context.scene.objects
                       if obj.type == "MESH" and obj is not self.obj and not obj.hide_render
                       and obj not in keep]

    def bake_cycles(self, samples, seed=0):
        """(P, 3) Cycles' DIFFUSE DIRECT + INDIRECT + COLOR bake at the probe vertices: the
        reflected radiance B - E. The scene's meshes are hidden from the render meanwhile
        (restored after)."""
        scene = bpy.context.scene
        reference_settings(scene, samples, seed)
        mesh = self.obj.data
        attribute = mesh.color_attributes.get("cycles") or \
            mesh.color_attributes.new("cycles", "FLOAT_COLOR", "POINT")
        mesh.color_attributes.active_color = attribute
        for obj in self.hidden:
            obj.hide_render = True
        try:
            for obj in bpy.context.view_layer.objects:
                obj.select_set(obj is self.obj)
            bpy.context.view_layer.objects.active = self.obj
            bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "INDIRECT", "COLOR"},
                                target="VERTEX_COLORS")
        finally:
            for obj in self.hidden:
                obj.hide_render = False
        values = np.empty(len(mesh.vertices) * 4, np.float32)
        mesh.color_attributes["cycles"].data.foreach_get("color", values)
        return values.reshape(-1, 4)[:, :3].astype(np.float64)

    def remove(self):
        mesh = self.obj.data
        bpy.data.objects.remove(self.obj)
        bpy.data.meshes.remove(mesh)


def _surface_shader_socket(material):
    """(node tree, the socket feeding the active Material Output's Surface, that output)."""
    tree = material.node_tree
    outputs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    output = next((n for n in outputs if n.is_active_output), outputs[0] if outputs else None)
    if output is None or not output.inputs["Surface"].is_linked:
        return tree, None, output
    return tree, output.inputs["Surface"].links[0].from_socket, output


def _add_emission(material, color_socket_factory, strength, name):
    """A copy of `material` whose surface is (its shader) + Emission(color x strength); the
    color comes from `color_socket_factory(tree)` (a node output socket)."""
    copy = material.copy()
    copy.name = name
    tree, shader, output = _surface_shader_socket(copy)
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = strength
    tree.links.new(color_socket_factory(tree), emission.inputs["Color"])
    if shader is None:
        tree.links.new(emission.outputs[0], output.inputs["Surface"])
    else:
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(shader, add.inputs[0])
        tree.links.new(emission.outputs[0], add.inputs[1])
        tree.links.new(add.outputs[0], output.inputs["Surface"])
    return copy


def add_painted_lights(context):
    """Gives Cycles the painted lights HiRad adds at run time, so a render or bake of the scene
    shows them (call after every HiRad step: the changed materials would read as a material
    change). Returns the objects and materials made.

    - A mask (`hirad.emit_mask` over `hirad.emit_uv_map`) or vertex paint (`hirad_emit`):
      each material slot of the object gets a copy whose surface adds an Emission of the
      image / attribute color x `hirad.emit_strength`.
    - A stencil: a render copy of its mesh (excluded from HiRad) whose polygons each have
      the material of the surface under them (found by a ray along the polygon's normal, the
      surface's own material, as HiRad's face keeps it) plus the Emission stencil_color x
      stencil_strength, so the copy reflects (and emits) as that surface does and shadows it.
    All emission is made one-sided (make_emission_one_sided). Stencil copies face the side
    their surface faces.
    """
    made_objects, made_materials = [], []
    depsgraph = context.evaluated_depsgraph_get()
    scene = context.scene
    originals = {(obj.name, k): slot.material for obj in scene.objects if obj.type == "MESH"
                 for k, slot in enumerate(obj.material_slots)}
    for obj in list(scene.objects):
        if obj.type != "MESH":
            continue
        props = obj.hirad
        if props.is_stencil:
            made_objects.append(_stencil_for_cycles(context, depsgraph, obj, originals,
                                                     made_materials))
            continue
        factory = None
        if props.emit_mask is not None:
            mask, uv_map = props.emit_mask, props.emit_uv_map

            def factory(tree, mask=mask, uv_map=uv_map):
                texture = tree.nodes.new("ShaderNodeTexImage")
                texture.image = mask
                texture.interpolation = "Closest"  # HiRad's mask is piecewise constant
                texture.extension = "EXTEND"
                if uv_map:
                    uv = tree.nodes.new("ShaderNodeUVMap")
                    uv.uv_map = uv_map
                    tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
                return texture.outputs["Color"]
        elif "hirad_emit" in obj.data.color_attributes:
            def factory(tree):
                attribute = tree.nodes.new("ShaderNodeAttribute")
                attribute.attribute_name = "hirad_emit"
                return attribute.outputs["Color"]
        if factory is None:
            continue
        for slot in obj.material_slots:
            if slot.material is None:
                continue
            copy = _add_emission(slot.material, factory, props.emit_strength,
                                 f"{slot.material.name} + {obj.name} paint")
            slot.link = "OBJECT"
            slot.material = copy
            made_materials.append(copy)
    make_emission_one_sided(made_materials)
    return made_objects, made_materials


STENCIL_SURFACE_SEARCH = 1e-2  # scene units: how far from a stencil its surface is looked for


def _surface_under(context, depsgraph, centre, normal, skip):
    """(object, polygon index, hit normal (3,)) of the nearest surface within
    STENCIL_SURFACE_SEARCH of `centre` along +-`normal`, or None. Hits on objects named in
    `skip` are stepped over: a ray started in a stencil's own plane hits the stencil (and its
    render copy) at distance 0."""
    best = None
    for direction in (-normal, normal):
        origin, travelled = centre.copy(), 0.0
        while travelled < STENCIL_SURFACE_SEARCH:
            hit, location, hit_normal, index, hit_obj, _ = context.scene.ray_cast(
                depsgraph, origin.tolist(), direction.tolist(),
                distance=STENCIL_SURFACE_SEARCH - travelled)
            if not hit:
                break
            location = np.array(location)
            step = float(np.dot(location - origin, direction))
            if hit_obj.original.name in skip:
                nudge = 1e-6 * max(1.0, float(np.abs(location).max()))
                origin = location + nudge * direction
                travelled += step + nudge
                continue
            if best is None or travelled + step < best[0]:
                best = (travelled + step, hit_obj.original, index, np.array(hit_normal))
            break
    return None if best is None else best[1:]


def _stencil_for_cycles(context, depsgraph, stencil, originals, made_materials):
    """The render copy of one stencil (see add_painted_lights). Each polygon takes the
    material of the surface under its centre (`originals`: (object name, slot) -> the slot's
    material before add_painted_lights changed any) plus Emission(stencil_color x
    stencil_strength), and faces the way that surface faces. Raises ValueError for a polygon
    with no surface within STENCIL_SURFACE_SEARCH: HiRad lights no face from it, and Cycles
    would not know what it reflects."""
    import bmesh

    mesh = stencil.data.copy()
    name = f"{stencil.name} (Cycles)"
    matrix = np.array(stencil.matrix_world)
    color = np.array(stencil.hirad.stencil_color)
    strength = float(stencil.hirad.stencil_strength)
    materials, material_index, flip = {}, [], []
    for polygon in mesh.polygons:
        world = np.array([matrix[:3, :3] @ np.array(mesh.vertices[v].co) + matrix[:3, 3]
                          for v in polygon.vertices])
        centre = world.mean(axis=0)
        normal = np.zeros(3)
        for a, b in zip(world, np.roll(world, -1, axis=0)):
            normal += np.cross(a, b)
        normal /= np.linalg.norm(normal)
        surface = _surface_under(context, depsgraph, centre, normal, {stencil.name, name})
        if surface is None:
            raise ValueError(f"stencil '{stencil.name}' polygon {polygon.index}: no surface "
                             f"within {STENCIL_SURFACE_SEARCH} of it")
        hit_obj, index, hit_normal = surface
        flip.append(bool(np.dot(hit_normal, normal) < 0))  # face the way the surface faces
        polygons = hit_obj.data.polygons  # the evaluated mesh's index, on the original's
        slot = polygons[min(index, len(polygons) - 1)].material_index \
            if hit_obj.material_slots else -1
        under = originals.get((hit_obj.name, min(slot, len(hit_obj.material_slots) - 1)))
        if under not in materials:
            materials[under] = _stencil_material(under, color, strength,
                                                 f"{name} on {getattr(under, 'name', '-')}")
            made_materials.append(materials[under])
        material_index.append(list(materials).index(under))
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bm.faces.ensure_lookup_table()
    bmesh.ops.reverse_faces(bm, faces=[f for f, turn in zip(bm.faces, flip) if turn])
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.clear()
    for material in materials.values():
        mesh.materials.append(material)
    mesh.polygons.foreach_set("material_index", np.array(material_index, np.int32))
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj.matrix_world = stencil.matrix_world
    obj.hirad.exclude = True
    context.scene.collection.objects.link(obj)
    return obj


def _stencil_material(under, color, strength, name):
    """The surface material `under` (None: black) + Emission(color x strength)."""
    if under is None or under.node_tree is None:
        under = bpy.data.materials.new(name)
        if bpy.app.version < (5, 0, 0):  # 5.0 deprecates use_nodes: materials use nodes
            under.use_nodes = True
        under.node_tree.nodes.clear()
        under.node_tree.nodes.new("ShaderNodeOutputMaterial")
        made = under
    else:
        made = None

    def constant(tree):
        rgb = tree.nodes.new("ShaderNodeRGB")
        rgb.outputs[0].default_value = (*color, 1.0)
        return rgb.outputs[0]

    copy = _add_emission(under, constant, strength, name)
    if made is not None:
        bpy.data.materials.remove(made)
    return copy


def _corner_uvs(source, loops, uv_map):
    """(k, 2) UVs of the exported corners (their loops) of one face, from the source object's
    UV map `uv_map`; zeros when there is none (the loops are the original mesh's, as the
    export marks writable chunks)."""
    obj = bpy.data.objects.get(source.name) if uv_map else None
    layer = obj.data.uv_layers.get(uv_map) if obj is not None and obj.type == "MESH" else None
    if layer is None or not source.writable:
        return np.zeros((len(loops), 2))
    return np.array([layer.data[int(loop)].uv[:] for loop in loops])


def _corner_colors(source, loops, name):
    """(k, 3) linear RGB of color attribute `name` at the exported corners (their loops) of
    one face of the source object; zeros when it has none."""
    obj = bpy.data.objects.get(source.name) if name else None
    mesh = obj.data if obj is not None and obj.type == "MESH" else None
    attribute = mesh.color_attributes.get(name) if mesh is not None else None
    if attribute is None or not source.writable:
        return np.zeros((len(loops), 3))
    if attribute.domain == "POINT":
        return np.array([attribute.data[mesh.loops[int(loop)].vertex_index].color[:3]
                         for loop in loops])
    return np.array([attribute.data[int(loop)].color[:3] for loop in loops])


def grid_cuts(exported, spacing, lo=2, hi=32):
    """(F,) grid cuts per exported face so that probe points lie about `spacing` (m) apart:
    sqrt(area) / spacing, clipped to [lo, hi]."""
    from hirad.core import scene_data

    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    return np.clip(np.round(np.sqrt(areas) / spacing), lo, hi).astype(np.int64)


def _dedupe(quad):
    """A grid quad, or the triangle of a degenerate quad (a repeated last index)."""
    out = []
    for i in quad:
        if i not in out:
            out.append(int(i))
    return out


def _source_material(source, polygon):
    """The material Blender renders polygon `polygon` of the exported object with."""
    obj = bpy.data.objects.get(source.name)
    if obj is None or obj.type != "MESH" or not obj.material_slots:
        return None
    index = obj.data.polygons[polygon].material_index if polygon < len(obj.data.polygons) \
        else 0
    return obj.material_slots[min(index, len(obj.material_slots) - 1)].material


def relative_l2(values, reference, weight):
    """sqrt(sum_p w_p |values_p - reference_p|^2 / sum_p w_p |reference_p|^2), RGB combined
    (the metric of bench_solve / bench_dynamic)."""
    w = np.asarray(weight, float)[:, None]
    num = float(np.sum(w * (values - reference) ** 2))
    den = float(np.sum(w * reference ** 2))
    return float(np.sqrt(num / den)) if den > 0 else float("nan")
