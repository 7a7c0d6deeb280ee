"""addon/core/lights.py: face geometry and exact 2D clipping, against areas computed by hand;
plus the scene helpers the other test_core_* files share (they import them from here).
"""

import os
import subprocess
import sys

import numpy as np
import pytest

import _hirad
import builders
from core.lights import (DesiredLight, FaceGeometry, clip_to_triangle, pad_polygons,
                         polygon_area_centroid, signed_area_2d, triangulate_2d)

ROOT = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir)
CORNELL = os.path.join(ROOT, "scenes", "cornell_box.obj")

# --- shared helpers ---------------------------------------------------------------------


class Built:
    """A _hirad.Scene plus the loop layout of everything added, as the Blender glue would
    export it: per-loop world positions, loop_start, loop_total, solver face ids."""

    def __init__(self):
        self.scene = _hirad.Scene()
        self.positions, self.totals, self.meshes = [], [], {}

    def add(self, name, vertices, sizes, indices, reflectance, emission=None):
        vertices, sizes = np.asarray(vertices, float), np.asarray(sizes)
        first = self.scene.add_mesh(vertices, sizes, indices,
                                    builders.rgb_rows(reflectance, len(sizes)), emission)
        self.meshes[name] = np.arange(first, first + len(sizes))
        self.positions.append(vertices[np.asarray(indices)])
        self.totals.append(sizes)
        return self.meshes[name]

    def faces(self, name=None):
        """FaceGeometry of one mesh (loops of that mesh only) or of the whole scene."""
        totals = np.concatenate(self.totals)
        start = np.concatenate([[0], np.cumsum(totals)[:-1]])
        all_faces = FaceGeometry(np.concatenate(self.positions), start, totals)
        if name is None:
            return all_faces
        ids = self.meshes[name]
        pos = np.concatenate([all_faces.corners(f) for f in ids])
        tot = totals[ids]
        return FaceGeometry(pos, np.concatenate([[0], np.cumsum(tot)[:-1]]), tot, ids)


ROOM_WALLS = {
    "floor": ((0, 0, 0), (0, 0, 1), (1, 0, 0)),  # y = 0, lit side +y
    "ceiling": ((0, 1, 0), (1, 0, 0), (0, 0, 1)),  # y = 1, -y
    "left": ((0, 0, 0), (0, 1, 0), (0, 0, 1)),  # x = 0, +x
    "right": ((1, 0, 0), (0, 0, 1), (0, 1, 0)),  # x = 1, -x
    "back": ((0, 0, 0), (1, 0, 0), (0, 1, 0)),  # z = 0, +z
    "front": ((0, 0, 1), (0, 1, 0), (1, 0, 0)),  # z = 1, -z
}


def room(n=2, emit=None, light=5.0):
    """A closed unit box room (metres) of n x n quads per wall, reflectance 0.5, the base
    light on the first ceiling quad; emit = {(wall, quad index): radiance} adds emitters."""
    b = Built()
    for name, (o, u, v) in ROOM_WALLS.items():
        vertices, sizes, indices = builders.quad_grid(o, u, v, n, n)
        em = np.zeros((len(sizes), 3))
        if name == "ceiling":
            em[0] = light
        for (wall, k), e in (emit or {}).items():
            if wall == name:
                em[k] = e
        b.add(name, vertices, sizes, indices, 0.5, em)
    return b


def cornell():
    """The Cornell box (millimetres) as loaded by _hirad.load_obj, with its loop layout read
    from the same OBJ (corner order as in the file, which is the solver's)."""
    scene, info = _hirad.load_obj(CORNELL)
    vertices, totals, positions, names, owner = [], [], [], [], []
    with open(CORNELL) as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "o":
                names.append(parts[1])
            elif parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
                positions.extend(vertices[i] for i in idx)
                totals.append(len(idx))
                owner.append(names[-1])
    assert names == info["mesh_names"] and len(totals) == scene.num_faces
    totals = np.array(totals)
    faces = FaceGeometry(np.array(positions), np.concatenate([[0], np.cumsum(totals)[:-1]]),
                         totals)
    face = {n: scene.mesh_range(i)["first_face"] for i, n in enumerate(names)}
    return scene, faces, face


def solved(scene, **settings):
    s = _hirad.Solver(scene, **settings)
    s.solve()
    return s


def rel_max(a, b):
    """Largest difference relative to the largest value: the solver's tolerance measure."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def face_error(a, b, areas):
    """Area-weighted relative L2 between two (F, 3) face radiosities (test_dynamic's)."""
    return float(np.sqrt(np.sum(areas[:, None] * (a - b) ** 2)
                         / np.sum(areas[:, None] * b ** 2)))


def leaf_power(solver, face):
    """(3,) sum over face's leaves of emission x area (W sr^-1 m^-2 x units^2): the emitted
    power / pi of the face. Also the leaves' centroids (N, 3) and powers (N, 3)."""
    el = solver.elements()
    sel = el["leaf"] & (el["face"] == face)
    p = el["emission"][sel] * el["area"][sel][:, None]
    return p.sum(axis=0), el["centroid"][sel], p


# --- clipping and triangulation ---------------------------------------------------------


def test_clip_square_by_triangles_either_winding():
    square = np.array([[[0.0, 0], [1, 0], [1, 1], [0, 1]]])
    for tri, area, centroid in [
        ([[0, 0], [2, 0], [0, 2]], 1.0, (0.5, 0.5)),  # contains the square
        ([[0, 0], [1, 0], [0, 1]], 0.5, (1 / 3, 1 / 3)),  # half of it
    ]:
        for t in (np.array(tri, float), np.array(tri, float)[::-1]):
            pts, counts = clip_to_triangle(square, np.array([4]), t)
            a, c = polygon_area_centroid(pts, counts)
            assert abs(abs(a[0]) - area) < 1e-14
            np.testing.assert_allclose(c[0], centroid, atol=1e-14)
    # A triangle whose edge x = 0.5 + 0.375 (y + 1) crosses the square: inside both is the
    # right triangle between x = 0.875 (at y = 0) and x = 1 (reached at y = 1/3), legs
    # 0.125 and 0.125 / 0.375.
    pts, counts = clip_to_triangle(square, np.array([4]), np.array([[0.5, -1], [2, -1], [2, 3]]))
    a, _ = polygon_area_centroid(pts, counts)
    assert abs(abs(a[0]) - 0.5 * 0.125 * (0.125 / 0.375)) < 1e-14


def test_clip_concave_subject_exact_area():
    # An L (area 3) against triangles of a big square's fan: the pieces sum to 3.
    ell = np.array([[0.0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    pts, counts = pad_polygons([ell, ell])
    total = np.zeros(2)
    for tri in ([[-1, -1], [3, -1], [3, 3]], [[-1, -1], [3, 3], [-1, 3]]):
        p, c = clip_to_triangle(pts, counts, np.array(tri, float))
        total += np.abs(polygon_area_centroid(p, c)[0])
    np.testing.assert_allclose(total, 3.0, rtol=1e-14)
    # The diagonal x = y halves it by symmetry.
    p, c = clip_to_triangle(pts[:1], counts[:1], np.array([[-1.0, -1], [3, -1], [3, 3]]))
    assert abs(abs(polygon_area_centroid(p, c)[0][0]) - 1.5) < 1e-14


def test_triangulate_concave_covers_polygon():
    ell = np.array([[0.0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    for q in (ell, ell[::-1]):
        tris = triangulate_2d(q)
        assert tris.shape == (4, 3)
        areas = [signed_area_2d(q[t]) for t in tris]
        # Every triangle keeps the polygon's winding, and they tile it.
        assert np.all(np.sign(areas) == np.sign(signed_area_2d(q)))
        assert abs(sum(abs(a) for a in areas) - 3.0) < 1e-14
    np.testing.assert_array_equal(triangulate_2d(np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])),
                                  [[0, 1, 2], [0, 2, 3]])


# --- FaceGeometry -----------------------------------------------------------------------


def test_face_geometry_planes_match_the_scene():
    b = room(n=2)
    faces = b.faces()
    assert faces.num_faces == 24
    np.testing.assert_allclose(faces.area, 0.25, rtol=1e-14)
    back = b.meshes["back"]
    np.testing.assert_allclose(faces.normal[back], np.tile([0, 0, 1.0], (4, 1)), atol=1e-15)
    np.testing.assert_allclose(np.cross(faces.axis_u, faces.axis_v), faces.normal, atol=1e-15)
    assert faces.valid.all()
    sub = b.faces("back")
    np.testing.assert_array_equal(sub.face_ids, back)
    np.testing.assert_allclose(sub.centroid, faces.centroid[back])
    joined = FaceGeometry.concatenate([b.faces("floor"), b.faces("back")])
    np.testing.assert_array_equal(joined.face_ids, np.concatenate([b.meshes["floor"], back]))
    np.testing.assert_allclose(joined.area, 0.25)


def test_face_geometry_degenerate_and_bad_input():
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0]])
    faces = FaceGeometry(pos, np.array([0, 3]), np.array([3, 3]))
    np.testing.assert_array_equal(faces.valid, [False, True])
    with pytest.raises(ValueError, match="face 0 .* 2 corners"):
        FaceGeometry(pos, np.array([0]), np.array([2]))
    with pytest.raises(ValueError, match="outside the 6 positions"):
        FaceGeometry(pos, np.array([0, 4]), np.array([3, 3]))
    bad = pos.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="loop 4 .*not finite"):
        FaceGeometry(bad, np.array([0, 3]), np.array([3, 3]))
    with pytest.raises(ValueError, match="kind"):
        DesiredLight(0, "disk", np.ones(3))
    with pytest.raises(ValueError, match="emission"):
        DesiredLight(0, "polygon", [-1.0, 0, 0], polygon=pos[:3])


def test_core_never_imports_bpy():
    code = ("import sys; import core.lights, core.paint, core.stencil, core.lightsync; "
            "sys.exit(1 if 'bpy' in sys.modules else 0)")
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "addon"))
    assert subprocess.run([sys.executable, "-c", code], env=env).returncode == 0
