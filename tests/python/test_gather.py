"""radiosity_at(..., gather=True): the final gather at sample points.

Expected numbers: the radiosity equation at a point, B - E = rho E F(point <- emitter),
with F by Lambert's formula (builders.lambert_ff, numpy) and, opposite a rectangle's
centre, by Howell's catalogue (section B, differential element to a parallel rectangle
on its normal through the centre); the closed box's B = E / (1 - rho) (reference
README).
"""

import numpy as np
import pytest

import _hirad
import builders
from conftest import small_room


def howell_centre_ff(a, b, c):
    """Differential element to a parallel a x b rectangle at distance c whose centre
    lies on the element's normal: F = 2/pi [X/sqrt(1+X^2) atan(Y/sqrt(1+X^2)) +
    Y/sqrt(1+Y^2) atan(X/sqrt(1+Y^2))], X = a/2c, Y = b/2c."""
    x, y = a / (2 * c), b / (2 * c)
    sx, sy = np.sqrt(1 + x * x), np.sqrt(1 + y * y)
    return 2 / np.pi * (x / sx * np.arctan(y / sx) + y / sy * np.arctan(x / sy))


def floor_under_square(c, emission=1.0):
    """Face 0: the floor [0,1]^2 (rho 0.5) facing up; face 1: the unit square at height c
    facing down (rho 0), emitting `emission`. Returns the scene and face 1's corners."""
    scene = _hirad.Scene()
    builders.add_rect(scene, (0, 0, 0), (1, 0, 0), (0, 1, 0), 0.5)
    origin, u, v = (0, 0, c), (0, 1, 0), (1, 0, 0)
    builders.add_rect(scene, origin, u, v, 0.0, emission)
    return scene, builders.rect_corners(origin, u, v)


@pytest.mark.parametrize("c", [0.5, 1.0, 2.0])
def test_gather_direct_light_is_rho_e_f(c):
    scene, emitter = floor_under_square(c)
    s = builders.solve(scene, min_area=2e-3)
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(0.05, 0.95, (20, 2)), np.zeros(20)])
    points[0] = (0.5, 0.5, 0)
    b = s.radiosity_at(0, points, gather=True)
    expected = 0.5 * builders.lambert_ff(points, (0, 0, 1), emitter)
    assert expected[0] == pytest.approx(0.5 * howell_centre_ff(1, 1, c), rel=1e-12)
    # Nothing blocks: exact but for the point's lift off the floor (1e-5 of the scene).
    np.testing.assert_allclose(b[:, 0], expected, rtol=1e-4)
    np.testing.assert_array_equal(b[:, 1], b[:, 0])


def test_gather_closed_box_is_e_over_one_minus_rho():
    scene = _hirad.Scene()
    faces = builders.unit_cube_inward(scene, 0.5, 1.0)
    s = builders.solve(scene, min_area=2e-3)
    rng = np.random.default_rng(11)
    ids, points = [], []
    for f, (o, u, v, _) in enumerate(faces.values()):
        st = rng.uniform(0, 1, (20, 2))
        st[:5, 0] *= 0.01  # near an edge
        ids += [f] * len(st)
        points += list(np.asarray(o) + st[:, :1] * np.asarray(u) + st[:, 1:] * np.asarray(v))
    b = s.radiosity_at(np.array(ids), np.array(points), gather=True)
    np.testing.assert_allclose(b, 2.0, rtol=0.01)


def test_gather_is_the_default_and_false_the_reconstruction(room):
    s = builders.solve(room, min_area=2e-3)
    ids = np.arange(room.num_faces)
    points = np.full((room.num_faces, 3), 0.5)
    np.testing.assert_array_equal(s.radiosity_at(ids, points),
                                  s.radiosity_at(ids, points, gather=True))
    assert not np.array_equal(s.radiosity_at(ids, points),
                              s.radiosity_at(ids, points, gather=False))


def test_gather_same_seed_same_bits_on_one_and_two_threads():
    ids = np.arange(64) % 12  # small_room has 12 faces
    points = np.column_stack([np.linspace(0.1, 0.9, 64), np.linspace(0.9, 0.1, 64),
                              np.linspace(0.2, 0.8, 64)])
    out = [builders.solve(small_room(), min_area=2e-3, threads=t, seed=4)
           .radiosity_at(ids, points, gather=True) for t in (1, 2, 2)]
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_array_equal(out[1], out[2])


@pytest.mark.parametrize("method", ["naive", "ar", "fe"])
def test_gather_polygon_light_direct_light(method):
    # Whatever the method, the gather integrates the light's emission over its exact
    # coverage of each source, so the direct light is rho E F(point <- polygon): measured
    # 1.00003 (naive, AR) and 0.99989 (FE) of it; the smooth reconstruction gives 0.956,
    # 0.767 and 0.661 at the centre.
    scene, _ = floor_under_square(1.0, emission=None)
    s = builders.solve(scene, min_area=2e-3)
    light = np.array([[0.3, 0.3, 1], [0.7, 0.3, 1], [0.7, 0.7, 1], [0.3, 0.7, 1]])
    s.add_light(1, light, [1, 1, 1], method=method)
    b = s.radiosity_at([0], [[0.5, 0.5, 0]], gather=True)[0, 0]
    assert b == pytest.approx(0.5 * howell_centre_ff(0.4, 0.4, 1.0), rel=0.001)


@pytest.mark.parametrize("method", ["naive", "ar", "fe"])
def test_gather_skewed_polygon_light_matches_lambert(method):
    # A triangle whose edges run across the emitter's elements: at three floor points the
    # gathered direct light is rho E F by Lambert's formula (measured within 1.1e-4).
    scene, _ = floor_under_square(1.0, emission=None)
    s = builders.solve(scene, min_area=2e-3)
    triangle = np.array([[0.2, 0.25, 1], [0.85, 0.4, 1], [0.35, 0.8, 1]])
    s.add_light(1, triangle, [1, 1, 1], method=method)
    points = np.array([[0.5, 0.5, 0], [0.1, 0.9, 0], [0.8, 0.2, 0]])
    gathered = s.radiosity_at([0, 0, 0], points, gather=True)[:, 0]
    # Counter-clockwise seen from the floor below: the reversed corners.
    exact = 0.5 * builders.lambert_ff(points, (0, 0, 1), triangle[::-1])
    np.testing.assert_allclose(gathered, exact, rtol=1e-3)


@pytest.mark.parametrize("method", ["ar", "fe"])
def test_gather_mask_light_matches_its_pixels(method):
    # A 4 x 4 mask over the emitter with three pixels lit (one at half): the gathered direct
    # light is rho E times the coverage-weighted sum of the pixels' Lambert form factors.
    scene, corners = floor_under_square(1.0, emission=None)
    s = builders.solve(scene, min_area=2e-3)
    mask = np.zeros((4, 4))
    mask[0, 1], mask[2, 2], mask[3, 0] = 1.0, 1.0, 0.5
    uvs = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    s.add_mask_light(1, mask, uvs, [1, 1, 1], method=method)
    origin, u, v = corners[0], corners[1] - corners[0], corners[3] - corners[0]
    points = np.array([[0.5, 0.5, 0], [0.2, 0.7, 0]])
    exact = np.zeros(len(points))
    for i, j in zip(*np.nonzero(mask)):
        # Counter-clockwise seen from below, as the face's corners.
        pixel = np.array([origin + u * (j + a) / 4 + v * (i + b) / 4
                          for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))])
        exact += mask[i, j] * builders.lambert_ff(points, (0, 0, 1), pixel)
    gathered = s.radiosity_at([0, 0], points, gather=True)[:, 0]
    np.testing.assert_allclose(gathered, 0.5 * exact, rtol=1e-3)


def test_gather_bad_input_raises_value_error(room):
    s = builders.solve(room, min_area=2e-3)
    with pytest.raises(ValueError, match=r"points\[1\] is not finite"):
        s.radiosity_at([0, 1], [[0.5, 0.5, 0.5], [np.nan, 0, 0]], gather=True)
    with pytest.raises(ValueError, match=r"face_ids\[1\]: face 99"):
        s.radiosity_at([0, 99], [[0.5, 0.5, 0.5], [0, 0, 0]], gather=True)
    with pytest.raises(ValueError, match="face_ids has 1 entries but points has 2 rows"):
        s.radiosity_at([0], [[0.5, 0.5, 0.5], [0, 0, 0]], gather=True)
