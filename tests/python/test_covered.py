"""Covered surfaces (native/src/covered.h): the part of a face that another face facing the
same way covers, in its plane or at most 2e-3 of the scene's diagonal in front of it (a
painting on a wall, a rug, a poster, a decal), is cut away: no radiosity there, and it sends
nothing. Without it a coplanar cover's wall was lit as if bare (its shadow rays start in front
of both), and reflected light that cannot exist back into the room."""

import os

import numpy as np
import pytest

import _hirad
import builders

SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")
RHO = 0.5


def closed_room(painting=None, cut=False):
    """A closed unit box of reflectance RHO, the middle ninth of its ceiling emitting 1. The
    back wall z = 0 faces +z. painting (x0, x1, y0, y1, dz): a quad of reflectance 0.3 facing
    +z at z = dz. With cut the back wall is only its part x > x1 (the painting's x0 must be
    0 and it must span the wall's height: the covered part cut away by hand). Returns the
    scene and {name: mesh}."""
    scene = _hirad.Scene()
    meshes = {}
    for name, (o, u, v) in {
        "floor": ((0, 0, 0), (0, 0, 1), (1, 0, 0)),
        "left": ((0, 0, 0), (0, 1, 0), (0, 0, 1)),
        "right": ((1, 0, 0), (0, 0, 1), (0, 1, 0)),
        "front": ((0, 0, 1), (0, 1, 0), (1, 0, 0)),
    }.items():
        meshes[name] = builders.add_rect(scene, o, u, v, RHO)
    x_back = painting[1] if cut else 0.0
    meshes["back"] = builders.add_rect(scene, (x_back, 0, 0), (1 - x_back, 0, 0), (0, 1, 0), RHO)
    for i in range(3):
        for j in range(3):
            light = 1.0 if (i, j) == (1, 1) else None
            builders.add_rect(scene, (i / 3, 1, j / 3), (1 / 3, 0, 0), (0, 0, 1 / 3), RHO, light)
    if painting is not None:
        x0, x1, y0, y1, dz = painting
        meshes["painting"] = builders.add_rect(scene, (x0, y0, dz), (x1 - x0, 0, 0),
                                               (0, y1 - y0, 0), 0.3)
    return scene, meshes


def first_face(scene, mesh):
    return scene.mesh_range(mesh)["first_face"]


def reflected_power(solver):
    """sum over leaves of A (B - E), per channel."""
    el = solver.elements()
    leaf = el["leaf"]
    return (el["area"][leaf, None] * (el["radiosity"][leaf] - el["emission"][leaf])).sum(axis=0)


def wall_points(x0, x1, y0, y1, n=5):
    g = (np.arange(n) + 0.5) / n
    return np.array([[x0 + (x1 - x0) * a, y0 + (y1 - y0) * b, 0.0] for a in g for b in g])


@pytest.mark.parametrize("painting", [(0, 1, 0, 0.5, 0.0), (0, 1, 0, 1, 1e-3)])
def test_a_wall_covered_whole_gets_nothing(painting):
    # Covered by two coplanar quads (its lower half, the painting, and its upper half), or by
    # one quad of its own size 1 mm in front (the gap is 3.5 mm here). Exact: the wall has no
    # radiosity anywhere, and no patch.
    scene, m = closed_room(painting)
    if painting[3] < 1:
        builders.add_rect(scene, (0, 0.5, 0), (1, 0, 0), (0, 0.5, 0), 0.3)
    solver = builders.solve(scene)
    st = solver.stats()
    assert st["covered_faces"] == 1 and st["covered_area"] == pytest.approx(1.0, rel=1e-9)
    back, painting = first_face(scene, m["back"]), first_face(scene, m["painting"])
    b = solver.face_radiosity()
    assert np.all(b[back] == 0) and np.all(b[painting] > 0)
    pts = wall_points(0, 1, 0, 1)
    for gather in (False, True):
        assert np.all(solver.radiosity_at(np.full(len(pts), back), pts, gather=gather) == 0)
    assert not np.any(solver.elements()["face"] == back)  # no patch left


def test_a_half_covered_wall_reflects_as_the_wall_cut_away():
    # A coplanar quad over the back wall's half x < 0.5. The covered half gets exactly 0, the
    # other half its light, and the room's reflected power is the room's with that half cut
    # away by hand: measured identical (0.10320 both: the uncovered piece is the same quad as
    # the cut wall; the bound allows for meshes that differ). Before, the covered half was lit
    # and the room reflected more.
    painting = (0, 0.5, 0, 1, 0.0)
    scene, m = closed_room(painting)
    solver = builders.solve(scene)
    cut_scene, cut_m = closed_room(painting, cut=True)
    cut = builders.solve(cut_scene)
    assert solver.stats()["covered_faces"] == 1 and cut.stats()["covered_faces"] == 0
    assert solver.stats()["covered_area"] == pytest.approx(0.5, rel=1e-9)
    power, cut_power = reflected_power(solver), reflected_power(cut)
    print("half covered: reflected power", power, "cut away", cut_power)
    np.testing.assert_allclose(power, cut_power, rtol=2e-3)
    back = first_face(scene, m["back"])
    covered, bare = wall_points(0, 0.5, 0, 1), wall_points(0.5, 1, 0, 1)
    for gather in (False, True):
        at = solver.radiosity_at(np.full(len(covered), back), covered, gather=gather)
        assert np.all(at == 0)
        at = solver.radiosity_at(np.full(len(bare), back), bare, gather=gather)
        ref = cut.radiosity_at(np.full(len(bare), first_face(cut_scene, cut_m["back"])), bare,
                               gather=gather)
        assert np.all(at > 0)
        np.testing.assert_allclose(at, ref, rtol=0.05)
    # The wall's face radiosity is the mean over its bare half: the cut wall's.
    np.testing.assert_allclose(solver.face_radiosity()[back],
                               cut.face_radiosity()[first_face(cut_scene, cut_m["back"])],
                               rtol=0.01)


def cornell_with_painting(dz):
    """The Cornell box (millimetres, diagonal 965: the cover gap is 1.9 mm) with a 250 mm
    square painting of reflectance 0.5 facing the room dz in front of the back wall (z =
    559.2, face 6)."""
    scene, _ = _hirad.load_obj(os.path.join(SCENES_DIR, "cornell_box.obj"))
    if dz is not None:
        builders.add_rect(scene, (150, 200, 559.2 - dz), (0, 250, 0), (250, 0, 0), 0.5)
    return scene


def test_the_cornell_box_covers_nothing():
    # Its light fills the ceiling's hole exactly, in the ceiling's plane: faces side by side
    # in one plane do not cover each other.
    solver = builders.solve(cornell_with_painting(None), bf_epsilon=3e-3)
    assert solver.stats()["covered_faces"] == 0


@pytest.mark.parametrize("dz, covered", [(0.0, True), (1.0, True), (10.0, False)])
def test_a_painting_off_the_wall(dz, covered):
    # Behind the painting, B on the wall over B of the bare wall (no painting) at 25 points,
    # bf_epsilon 1e-3 (the default), measured: in its plane and 1 mm off, 0 (cut away); 10 mm
    # off (not covered) the gather 0.009 (light through the gap from the sides), the
    # reconstruction 0.13 (0.06 at bf_epsilon 1e-4: it blends in the lit leaves beside).
    back = 6
    pts = wall_points(150, 400, 200, 450) + np.array([0, 0, 559.2])
    ids = np.full(len(pts), back)
    bare = builders.solve(cornell_with_painting(None)).radiosity_at(ids, pts, gather=True)
    solver = builders.solve(cornell_with_painting(dz))
    assert solver.stats()["covered_faces"] == int(covered)
    behind = solver.radiosity_at(ids, pts, gather=True)[:, 0].mean() / bare[:, 0].mean()
    print(f"painting {dz} mm off the wall: behind / bare {behind:.4f}")
    if covered:
        assert behind == 0
    else:
        assert behind < 0.02


def test_faces_facing_apart_side_by_side_or_twice_do_not_cover():
    # A floor of 4 x 4 coplanar quads (edges shared), a quad on it facing down (a box's
    # bottom), one facing up but tilted 10 degrees, and a ceiling added twice (the same
    # mesh): none covers another.
    scene = _hirad.Scene()
    builders.add_rect(scene, (0, 0, 0), (0, 0, 1), (1, 0, 0), 0.5, 1.0, 4, 4)
    builders.add_rect(scene, (0.2, 0, 0.2), (0.3, 0, 0), (0, 0, 0.3), 0.5)  # faces -y
    t = np.radians(10)
    builders.add_rect(scene, (0.6, 0.0005, 0.6), (0, 0, 0.3), (0.3 * np.cos(t), 0.3 * np.sin(t),
                                                               0), 0.5)
    builders.add_rect(scene, (0, 1, 0), (1, 0, 0), (0, 0, 1), 0.5)  # a ceiling
    builders.add_rect(scene, (0, 1, 0), (1, 0, 0), (0, 0, 1), 0.5)  # and its copy
    solver = builders.solve(scene)
    assert solver.stats()["covered_faces"] == 0
