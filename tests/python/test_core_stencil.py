"""addon/core/stencil.py: stencil polygons -> polygon lights, on the real solver."""

import numpy as np
import pytest

from core.stencil import overlap_areas, stencil_lights
from test_core_lights import cornell, rel_max, room, solved

E = np.array([4.0, 3.0, 2.0])
# A skewed window on the room's back wall (z = 0, metres), over all four of its quads.
WINDOW = np.array([[0.3, 0.2, 0.0], [0.8, 0.3, 0.0], [0.7, 0.8, 0.0], [0.2, 0.7, 0.0]])


def shoelace_xy(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_stencil_on_wall_equals_add_light():
    """The window 0.5 mm in front of the wall, wound the other way, gives the same solution
    as add_light with the window itself on each quad it overlaps (FE, to rounding)."""
    b = room()
    faces = b.faces()
    stencil = (WINDOW + [0, 0, 0.0005])[::-1]
    lights = stencil_lights(faces, [stencil], E[None])
    back = b.meshes["back"]
    assert sorted(l.face for l in lights) == sorted(back.tolist())
    for light in lights:
        np.testing.assert_allclose(light.polygon[:, 2], 0.0, atol=1e-15)
        np.testing.assert_array_equal(light.emission, E)
    # The overlaps tile the window: the four quads' shares add up to its area.
    np.testing.assert_allclose(overlap_areas(faces, back, stencil).sum(), shoelace_xy(WINDOW),
                               rtol=1e-12)
    a, ref = solved(b.scene), solved(b.scene)
    for light in lights:
        light.add_to(a, "fe")
        ref.add_light(light.face, WINDOW, E, method="fe")
    err = rel_max(a.face_radiosity(), ref.face_radiosity())
    print("stencil vs add_light", err)
    assert err < 1e-12


def test_stencil_off_the_wall_or_tilted_lights_nothing():
    b = room()
    faces = b.faces()
    assert stencil_lights(faces, [WINDOW + [0, 0, 0.002]], E) == []  # 2 mm off: nothing
    assert len(stencil_lights(faces, [WINDOW - [0, 0, 0.0009]], E)) == 4  # 0.9 mm behind
    assert len(stencil_lights(faces, [WINDOW + [0, 0, 0.002]], E, tolerance=0.003)) == 4
    # Tilted by 5 degrees about x through the window's centre: its corners stay within
    # 0.3 * sin 5° = 26 mm, so a loose tolerance passes them, but the normal does not.
    c = WINDOW.mean(axis=0)
    t = np.radians(5)
    rot = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    tilted = (WINDOW - c) @ rot.T + c
    assert stencil_lights(faces, [tilted], E, tolerance=0.05) == []
    assert len(stencil_lights(faces, [tilted], E, tolerance=0.05, max_angle_degrees=6)) == 4
    # In the wall's plane but beside the room; zero emission; zero area.
    assert stencil_lights(faces, [WINDOW + [2.0, 0, 0]], E) == []
    assert stencil_lights(faces, [WINDOW], np.zeros(3)) == []
    assert stencil_lights(faces, [WINDOW[[0, 1, 1]]], E) == []


def test_stencil_touching_a_face_edge_makes_no_light():
    # The window's right half exactly: it touches the left quads along x = 0.5 only.
    b = room()
    faces = b.faces()
    half = np.array([[0.5, 0.1, 0.0], [0.9, 0.1, 0.0], [0.9, 0.9, 0.0], [0.5, 0.9, 0.0]])
    lights = stencil_lights(faces, [half], E)
    right = [f for f in b.meshes["back"] if faces.centroid[f, 0] > 0.5]
    assert sorted(l.face for l in lights) == sorted(right)
    s = solved(b.scene)
    for light in lights:  # none of them covers nothing: the solver takes all
        light.add_to(s, "fe")
    assert len(s.lights()) == 2


def test_cornell_back_wall_window_in_millimetres():
    """Cornell box units are mm, so 1 mm is tolerance=1.0; the window lands on the back
    wall only (not the floor or side walls it is near)."""
    scene, faces, face = cornell()
    quad = np.array([[150.0, 150, 559.2], [420, 120, 559.2], [380, 330, 559.2],
                     [180, 300, 559.2]])
    lights = stencil_lights(faces, [quad - [0, 0, 0.6]], E, tolerance=1.0)
    assert [l.face for l in lights] == [face["back_wall"]]
    assert stencil_lights(faces, [quad - [0, 0, 2.0]], E, tolerance=1.0) == []
    s, ref = solved(scene, bf_epsilon=3e-3), solved(scene, bf_epsilon=3e-3)
    lights[0].add_to(s, "ar")
    ref.add_light(face["back_wall"], quad, E, method="ar")
    assert rel_max(s.face_radiosity(), ref.face_radiosity()) < 1e-12


def test_stencil_bad_input():
    b = room()
    faces = b.faces()
    with pytest.raises(ValueError, match="emissions must have shape"):
        stencil_lights(faces, [WINDOW, WINDOW], np.ones((3, 3)))
    with pytest.raises(ValueError, match="polygon 0 must have shape"):
        stencil_lights(faces, [WINDOW[:, :2]], E)
    with pytest.raises(ValueError, match="emission of polygon 1"):
        stencil_lights(faces, [WINDOW, WINDOW], [E, -E])


def test_concave_face_overlap_is_exact():
    """An L-shaped hexagon (area 0.12) whose fan from corner 0 would cross its notch: the
    overlap uses ear clipping, so a stencil inside the notch overlaps nothing, and a square
    over the L overlaps it by 0.09 - 0.04 (its part in the L's box minus the notch)."""
    b = room()
    ell = np.array([[0.6, 0.2, 0.5], [0.6, 0.4, 0.5], [0.4, 0.4, 0.5], [0.4, 0.6, 0.5],
                    [0.2, 0.6, 0.5], [0.2, 0.2, 0.5]])
    f = b.add("ell", ell, [6], np.arange(6), 0.5)[0]
    faces = b.faces()
    assert not faces.convex[f] and faces.convex[b.meshes["back"]].all()
    np.testing.assert_allclose(faces.area[f], 0.12, rtol=1e-12)
    notch = np.array([[0.41, 0.42, 0.5], [0.47, 0.42, 0.5], [0.47, 0.5, 0.5], [0.41, 0.5, 0.5]])
    square = np.array([[0.3, 0.3, 0.5], [0.7, 0.3, 0.5], [0.7, 0.7, 0.5], [0.3, 0.7, 0.5]])
    np.testing.assert_allclose(overlap_areas(faces, [f], notch), 0.0, atol=1e-15)
    np.testing.assert_allclose(overlap_areas(faces, [f], square), 0.05, rtol=1e-12)
    assert stencil_lights(faces, [notch], E) == []
    assert [l.face for l in stencil_lights(faces, [square], E)] == [f]
