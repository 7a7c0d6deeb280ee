"""The sun through openings in Blender: a Sun lamp shining through a window
hole marked `hirad.is_opening` onto the floor of a closed room, applied by `hirad.solve` (its
after-solve sync) and `hirad.update_lights`.

Room [0, 4] x [0, 4] x [0, 3] m, z up, faces inward; the west wall x = 0 has a hole y in
[1, 2.5], z in [0.5, 1.7] filled by a black pane (reflectance 0: bounce light escapes) marked
as an opening. The Sun lamp's +Z points toward the sun s; the window's image on the floor along
s is the parallelogram of (0, y, z) -> (-s_x z / s_z, y - s_y z / s_z, 0) (area 1.8 |s_x| / s_z
m^2, centroid the image of the window's centre (0, 1.75, 1.1)).

Analytic direct part: a floor point in the sun reflects rho S cos(theta) / pi more than one in
its shade (cos(theta) = s_z), the rest (bounce light) differs little between two points
0.9 m apart: the bounce is about 1 % of the direct part here (measured below), so 1 % is the
tolerance.
"""

import math

import bpy
import numpy as np
import pytest
from hirad.blender import sun as blender_sun
from hirad.blender.session import SESSION
from hirad.core import scene_data
from mathutils import Vector

import scenes

ROOM = (4.0, 4.0, 3.0)
WINDOW_Y, WINDOW_Z = (1.0, 2.5), (0.5, 1.7)
RHO_FLOOR = np.array([0.6, 0.5, 0.4])
STRENGTH = 50.0
COLOR = (1.0, 0.9, 0.8)


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


S1 = unit([-0.6, 0.25, 0.75])
S2 = unit([-0.7, -0.35, 0.62])


def quad_object(name, quads, material, normal):
    """A mesh object of quads (lists of 4 points), each wound counter-clockwise around
    `normal` (its lit side)."""
    verts, faces = [], []
    for q in quads:
        q = np.asarray(q, float)
        n = np.cross(q[1] - q[0], q[2] - q[1])
        if n @ normal < 0:
            q = q[::-1]
        faces.append(tuple(range(len(verts), len(verts) + 4)))
        verts += [tuple(p) for p in q]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.materials.append(material)
    return scenes.link(bpy.data.objects.new(name, mesh))


def window_room(direction=S1, angle=0.0):
    sx, sy, sz = ROOM
    wall = scenes.diffuse_material("wall", (0.5, 0.5, 0.5))
    floor = scenes.diffuse_material("floor", tuple(RHO_FLOOR))
    black = scenes.diffuse_material("hole", (0.0, 0.0, 0.0))
    quad_object("Floor", [[(0, 0, 0), (sx, 0, 0), (sx, sy, 0), (0, sy, 0)]], floor, [0, 0, 1])
    quad_object("Ceiling", [[(0, 0, sz), (sx, 0, sz), (sx, sy, sz), (0, sy, sz)]], wall,
                [0, 0, -1])
    quad_object("East", [[(sx, 0, 0), (sx, sy, 0), (sx, sy, sz), (sx, 0, sz)]], wall, [-1, 0, 0])
    quad_object("South", [[(0, 0, 0), (sx, 0, 0), (sx, 0, sz), (0, 0, sz)]], wall, [0, 1, 0])
    quad_object("North", [[(0, sy, 0), (sx, sy, 0), (sx, sy, sz), (0, sy, sz)]], wall,
                [0, -1, 0])
    ys, zs = (0.0, *WINDOW_Y, sy), (0.0, *WINDOW_Z, sz)
    west = [[(0, ys[i], zs[j]), (0, ys[i + 1], zs[j]), (0, ys[i + 1], zs[j + 1]),
             (0, ys[i], zs[j + 1])] for j in range(3) for i in range(3) if (i, j) != (1, 1)]
    quad_object("West", west, wall, [1, 0, 0])
    (y0, y1), (z0, z1) = WINDOW_Y, WINDOW_Z
    pane = quad_object("Window", [[(0, y0, z0), (0, y1, z0), (0, y1, z1), (0, y0, z1)]], black,
                       [1, 0, 0])
    pane.hirad.is_opening = True
    data = bpy.data.lights.new("Sun", "SUN")
    data.energy, data.color, data.angle = STRENGTH, COLOR, angle
    lamp = scenes.link(bpy.data.objects.new("Sun", data))
    aim(lamp, direction)
    return lamp


def aim(lamp, direction):
    lamp.rotation_euler = Vector(direction).to_track_quat("Z", "Y").to_euler()
    bpy.context.view_layer.update()


def image_centroid(s):
    """(2,) the floor image of the window's centre along s."""
    y, z = np.mean(WINDOW_Y), np.mean(WINDOW_Z)
    return np.array([-s[0] * z / s[2], y - s[1] * z / s[2]])


def image_polygon(s):
    (y0, y1), (z0, z1) = WINDOW_Y, WINDOW_Z
    return np.array([(-s[0] * z / s[2], y - s[1] * z / s[2])
                     for y, z in ((y0, z0), (y1, z0), (y1, z1), (y0, z1))])


def floor_radiosity(points_xy):
    """(N, 3) the solution's radiosity at floor points (x, y)."""
    result = SESSION.result
    exported = result.exported
    face = int(exported.chunk_faces[scene_data.chunk_of(exported, "Floor")])
    pts = np.column_stack([points_xy, np.zeros(len(points_xy))])
    return result.solver.radiosity_at(np.full(len(pts), face), pts)


def direct(s):
    return RHO_FLOOR * np.array(COLOR) * STRENGTH * s[2] / math.pi


def bright_centroid(s):
    """Centroid (2,) and area (m^2) of the floor points of a 2 cm grid whose radiosity is
    above the shade's plus half the direct part (the sun patch as the solution has it)."""
    step = 0.02
    c = (np.arange(int(ROOM[0] / step)) + 0.5) * step
    xx, yy = np.meshgrid(c, c)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    b = floor_radiosity(pts)[:, 0]
    shade = np.median(b)  # most of the floor is in the shade
    lit = b > shade + 0.5 * direct(s)[0]
    return pts[lit].mean(axis=0), lit.sum() * step * step


def test_solve_includes_the_sun_with_its_analytic_direct_part():
    window_room(S1)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    lights = SESSION.result.solver.lights()
    floor = int(SESSION.result.exported.chunk_faces[scene_data.chunk_of(SESSION.result.exported,
                                                                        "Floor")])
    assert [light["face"] for light in lights] == [floor]
    np.testing.assert_allclose(lights[0]["emission"], direct(S1), rtol=1e-6)  # float32 lamp
    lit_point = image_centroid(S1)
    shade_point = lit_point + [0.9, 0.0]
    b = floor_radiosity(np.array([lit_point, shade_point]))
    difference = b[0] - b[1]
    print(f"\nsunlit {b[0]}, shade {b[1]}, difference {difference}, analytic {direct(S1)}; "
          f"bounce at the shade point {b[1] / direct(S1)} of the direct part")
    assert np.all(b[1] > 0)  # the bounce reaches the shade
    np.testing.assert_allclose(difference, direct(S1), rtol=0.01)
    # The patch as the solution has it: centroid and area of the analytic image, within the
    # 2 cm grid and the mask's 4 cm texels (one texel along the perimeter: 5.1 m x 0.04 m).
    centroid, area = bright_centroid(S1)
    exact = 1.8 * abs(S1[0]) / S1[2]
    print(f"patch centroid {centroid} (analytic {image_centroid(S1)}), area {area:.4f} m^2 "
          f"(analytic {exact:.4f})")
    assert np.linalg.norm(centroid - image_centroid(S1)) < 0.02
    assert abs(area - exact) < 0.2


def _inside(polygon, point):
    """Point in a convex polygon (either winding)."""
    edges = np.roll(polygon, -1, 0) - polygon
    cross = edges[:, 0] * (point[1] - polygon[:, 1]) - edges[:, 1] * (point[0] - polygon[:, 0])
    return bool(np.all(cross >= 0) or np.all(cross <= 0))


def test_update_lights_moves_the_patch_with_the_sun():
    lamp = window_room(S1)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    c1, c2 = image_centroid(S1), image_centroid(S2)
    # Each sun's patch centre lies outside the other sun's patch.
    assert not _inside(image_polygon(S2), c1) and not _inside(image_polygon(S1), c2)
    before = floor_radiosity(np.array([c1, c2]))[:, 0]
    aim(lamp, S2)
    assert bpy.ops.hirad.update_lights(method="AR") == {"FINISHED"}
    after = floor_radiosity(np.array([c1, c2]))[:, 0]
    centroid, area = bright_centroid(S2)
    exact = 1.8 * abs(S2[0]) / S2[2]
    print(f"\nbefore {before}, after {after}; direct {direct(S1)[0]:.4f} then "
          f"{direct(S2)[0]:.4f}; patch centroid {centroid} (analytic {c2}), moved "
          f"{np.linalg.norm(centroid - c1):.4f} m (analytic {np.linalg.norm(c2 - c1):.4f}), "
          f"area {area:.4f} (analytic {exact:.4f})")
    # The old centre went from sunlit to shade, the new one the other way, each by the
    # direct part of its sun (the bounce at the two points changes by well under 1 %).
    np.testing.assert_allclose(before[0] - after[0], direct(S1)[0], rtol=0.02)
    np.testing.assert_allclose(after[1] - before[1], direct(S2)[0], rtol=0.02)
    assert np.linalg.norm(centroid - c2) < 0.02
    assert abs(area - exact) < 0.2
    # Lights: one sun mask on the floor, at the new sun's emission.
    lights = SESSION.result.solver.lights()
    assert len(lights) == 1
    np.testing.assert_allclose(lights[0]["emission"], direct(S2), rtol=1e-6)


def test_reads_suns_and_openings():
    """read_suns: direction = the lamp's +Z, strength, colour; hidden and excluded suns and
    black ones are left out; opening_faces marks the pane's face only."""
    lamp = window_room(S1, angle=0.01)
    suns = blender_sun.read_suns(bpy.context)
    assert len(suns) == 1
    np.testing.assert_allclose(suns[0].direction, S1, atol=1e-6)
    assert suns[0].strength == pytest.approx(STRENGTH)
    np.testing.assert_allclose(suns[0].color, COLOR, rtol=1e-6)
    assert suns[0].angle == pytest.approx(0.01)
    from hirad.blender.export import export_scene

    exported = export_scene(bpy.context)
    assert not any("Sun" in w for w in exported.warnings)  # a Sun is not an ignored light
    openings = blender_sun.opening_faces(exported)
    window = int(exported.chunk_faces[scene_data.chunk_of(exported, "Window")])
    assert np.flatnonzero(openings).tolist() == [window]
    # The paint signature (what the live mode compares) follows the sun and the openings.
    from hirad.blender import paint_read

    first = paint_read.read_paint(bpy.context, exported).signature()
    assert paint_read.read_paint(bpy.context, exported).signature() == first
    aim(lamp, S2)
    moved = paint_read.read_paint(bpy.context, exported).signature()
    assert moved != first
    bpy.data.objects["Window"].hirad.is_opening = False
    assert paint_read.read_paint(bpy.context, exported).signature() not in (first, moved)
    bpy.data.objects["Window"].hirad.is_opening = True
    lamp.hirad.exclude = True
    assert blender_sun.read_suns(bpy.context) == []
    lamp.hirad.exclude = False
    lamp.data.energy = 0.0
    assert blender_sun.read_suns(bpy.context) == []


CYCLES_SAMPLES = 128
PROBE_CUTS = 16


def test_sun_patch_matches_a_cycles_bake():
    """Cycles bakes B - E (tools/cycles_reference.py: DIFFUSE DIRECT + INDIRECT + COLOR at the
    vertices of a probe grid over the solver's faces, the reference settings) with the same
    Sun lamp (angle 0: a delta light, so the direct part has no noise) shining through the
    hole: the pane's probe faces are removed, so in Cycles the hole is a hole (light escapes
    to the black world, as HiRad's black opening absorbs it). Floor points more than 5 cm
    inside the window's analytic image are sunlit, more than 5 cm outside in the shade.

    Measured (128 samples): 22 sunlit points, HiRad / Cycles 0.9989; 199 shaded points (bounce
    light only), 0.938: the ~6 % loss of indirect light at MEDIUM that
    the validation states measure on the Cornell box (docs/validation.md)."""
    import os
    import sys

    import bmesh

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__)))), "tools"))
    import cycles_reference

    window_room(S1)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    result = SESSION.result
    exported = result.exported
    probe = cycles_reference.ProbeGrid(result, n=PROBE_CUTS)
    pane = int(exported.chunk_faces[scene_data.chunk_of(exported, "Window")])
    mesh = probe.obj.data
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bm.verts.ensure_lookup_table()
    doomed = [f for f in bm.faces if all(probe.face_id[v.index] == pane for v in f.verts)]
    bmesh.ops.delete(bm, geom=doomed, context="FACES_ONLY")
    bm.to_mesh(mesh)
    bm.free()
    assert len(mesh.vertices) == len(probe.face_id) and doomed
    cycles = probe.bake_cycles(CYCLES_SAMPLES, seed=0)
    hirad = result.solver.radiosity_at(probe.face_id, probe.points) \
        - exported.emission[probe.face_id]
    floor = int(exported.chunk_faces[scene_data.chunk_of(exported, "Floor")])
    on_floor = (probe.face_id == floor) & probe.interior
    polygon = image_polygon(S1)
    edges = np.roll(polygon, -1, 0) - polygon
    ccw = np.sum(edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1))
    inward = np.sign(ccw) * np.stack([-edges[:, 1], edges[:, 0]], 1)
    inward /= np.linalg.norm(edges, axis=1)[:, None]
    signed = np.einsum("pkd,kd->pk", probe.points[:, None, :2] - polygon[None], inward)
    inside = on_floor & np.all(signed > 0.05, axis=1)
    outside = on_floor & np.any(signed < -0.05, axis=1)
    ratio_lit = hirad[inside].sum(axis=0) / cycles[inside].sum(axis=0)
    ratio_shade = hirad[outside].sum(axis=0) / cycles[outside].sum(axis=0)
    print(f"\nCycles {CYCLES_SAMPLES} samples: {inside.sum()} sunlit floor points, HiRad / Cycles "
          f"{ratio_lit}; mean sunlit B - E Cycles {cycles[inside].mean(axis=0)}, HiRad "
          f"{hirad[inside].mean(axis=0)}, analytic direct {direct(S1)}; {outside.sum()} shaded "
          f"points, HiRad / Cycles {ratio_shade}, Cycles shade mean "
          f"{cycles[outside].mean(axis=0)}")
    assert inside.sum() >= 15 and outside.sum() >= 100
    np.testing.assert_allclose(ratio_lit, 1.0, atol=0.02)
    np.testing.assert_allclose(cycles[inside].mean(axis=0), direct(S1), rtol=0.03)
    np.testing.assert_allclose(ratio_shade, 1.0, atol=0.12)
