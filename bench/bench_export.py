"""Export benchmark: a ~100k-face scene read into arrays, timed. Run inside Blender:

    BLENDER_USER_SCRIPTS=DIR blender -b --factory-startup -P bench/bench_export.py -- [--repeat N]

with DIR/addons/hirad a symlink to addon/ (as tools/blender-tests.sh makes it). The scene: a
250 x 200 grid (50,000 quads), an emitting ceiling quad, and a cube cut 3 x 3 per side
(54 quads) instanced on the 1,000 vertices of a parent (vertex instancing) and shown once
itself: 104,055 faces in 1,003 chunks. Prints the seconds of the export (depsgraph ->
arrays), of the content hash and of building the native scene; asserts nothing.
"""

import argparse
import sys
import time

import addon_utils
import bmesh
import bpy
import numpy as np


def build_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("hirad", default_set=True)
    scene = bpy.context.scene
    grey = bpy.data.materials.new("Grey")
    grey.diffuse_color = (0.5, 0.5, 0.5, 1.0)
    lamp = bpy.data.materials.new("Lamp")
    lamp.use_nodes = True
    principled = lamp.node_tree.nodes["Principled BSDF"]
    (principled.inputs.get("Emission Color") or principled.inputs["Emission"]).default_value = \
        (1, 1, 1, 1)
    principled.inputs["Emission Strength"].default_value = 5.0

    grid = bpy.data.meshes.new("Grid")
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=250, y_segments=200, size=10.0)
    bm.to_mesh(grid)
    bm.free()
    grid.materials.append(grey)
    scene.collection.objects.link(bpy.data.objects.new("Floor", grid))

    ceiling = bpy.data.meshes.new("Ceiling")
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=2.0)
    bmesh.ops.reverse_faces(bm, faces=bm.faces[:])
    bm.to_mesh(ceiling)
    bm.free()
    ceiling.materials.append(lamp)
    light = bpy.data.objects.new("Ceiling", ceiling)
    light.location.z = 5.0
    scene.collection.objects.link(light)

    cube = bpy.data.meshes.new("Cube")
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=0.2)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=2, use_grid_fill=True)
    bm.to_mesh(cube)
    bm.free()
    cube.materials.append(grey)
    points = bpy.data.meshes.new("Points")
    xy = np.stack(np.meshgrid(np.linspace(-9, 9, 40), np.linspace(-9, 9, 25)), -1).reshape(-1, 2)
    points.vertices.add(len(xy))
    points.vertices.foreach_set("co", np.c_[xy, np.full(len(xy), 0.5)].ravel())
    holder = bpy.data.objects.new("Scatter", points)
    holder.instance_type = "VERTS"
    scene.collection.objects.link(holder)
    child = bpy.data.objects.new("Box", cube)
    child.parent = holder
    scene.collection.objects.link(child)
    bpy.context.view_layer.update()


def main():
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="bench_export.py")
    parser.add_argument("--repeat", type=int, default=3)
    options = parser.parse_args(args)
    build_scene()
    from hirad.blender.export import export_scene
    from hirad.core import scene_data

    depsgraph = bpy.context.evaluated_depsgraph_get()
    export_scene(bpy.context, depsgraph)  # warm-up: first evaluation, image/material caches
    rows = []
    for _ in range(options.repeat):
        start = time.perf_counter()
        exported = export_scene(bpy.context, depsgraph)
        middle = time.perf_counter()
        digest = exported.content_hash()
        hashed = time.perf_counter()
        native = scene_data.make_native_scene(exported)
        done = time.perf_counter()
        rows.append((middle - start, hashed - middle, done - hashed))
    print(f"bench_export: {exported.num_faces:,} faces, {len(exported.vertices):,} vertices, "
          f"{len(exported.sources):,} chunks, {native.num_meshes:,} native meshes "
          f"(hash {digest[:8]})")
    print(f"{'run':>4} {'export s':>10} {'hash s':>10} {'native s':>10}")
    for i, (export_s, hash_s, native_s) in enumerate(rows):
        print(f"{i:>4} {export_s:>10.3f} {hash_s:>10.3f} {native_s:>10.3f}")
    print(f"best export: {min(r[0] for r in rows):.3f} s")


main()
