"""`_hirad.RayCaster` (native/python/raycast_bindings.cpp): analytic hits on a unit square at
z = 1 of two triangles, misses, intervals, grazing and shared edges, threads, and the input
checks (ValueError naming the argument)."""

import numpy as np
import pytest

import _hirad

SQUARE_V = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
# Triangle 0 covers x > y, triangle 1 x < y; the shared edge is x = y.
SQUARE_T = np.array([[0, 1, 2], [0, 2, 3]])


@pytest.fixture(scope="module")
def square():
    return _hirad.RayCaster(SQUARE_V, SQUARE_T)


def test_hits_at_the_analytic_distance(square):
    assert square.num_triangles == 2
    origins = np.array([[0.75, 0.25, 0.0], [0.25, 0.75, 0.0], [0.75, 0.25, 3.0],
                        [0.0, 0.5, 0.0]])
    # Up to z = 1 (t = 1), up with |d| = 4 (t = 1/4), down from z = 3 (t = 2, the back
    # side counts), obliquely along (0.5, 0, 1) (t = 1, at (0.5, 0.5, 1) on the diagonal).
    directions = np.array([[0, 0, 1.0], [0, 0, 4.0], [0, 0, -1.0], [0.5, 0, 1.0]])
    t, prim = square.intersect(origins, directions)
    assert t.dtype == np.float64 and prim.dtype == np.int64 and t.shape == (4,)
    np.testing.assert_array_equal(t[:3], [1.0, 0.25, 2.0])
    assert t[3] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_array_equal(prim[:3], [0, 1, 0])
    assert prim[3] in (0, 1)
    hit = square.occluded(origins, directions)
    assert hit.dtype == np.bool_
    np.testing.assert_array_equal(hit, [True] * 4)


def test_misses(square):
    origins = np.array([[1.5, 0.5, 0], [0.5, -0.5, 0], [-1e-3, 0.5, 0], [0.5, 0.25, 0]])
    directions = np.array([[0, 0, 1.0]] * 3 + [[0, 0, -1.0]])
    t, prim = square.intersect(origins, directions)
    assert np.all(np.isinf(t)) and np.all(prim == -1)
    assert not square.occluded(origins, directions).any()


def test_interval(square):
    o, d = np.array([[0.75, 0.25, 0.0]] * 3), np.array([[0, 0, 1.0]] * 3)
    np.testing.assert_array_equal(square.occluded(o, d, t_far=[0.999, 1.001, np.inf]),
                                  [False, True, True])
    assert not square.occluded(o, d, t_far=0.999).any()
    assert not square.occluded(o, d, t_near=1.001).any()
    t, prim = square.intersect(o, d, t_far=0.5)
    assert np.all(prim == -1) and np.all(np.isinf(t))


def test_grazing_and_shared_edges(square):
    # In the square's plane: parallel, no hit (as Embree does).
    assert not square.occluded([[-1.0, 0.5, 1.0]], [[1.0, 0, 0]])[0]
    # Through the shared diagonal: watertight (robust scene), every ray hits at t = 1.
    s = np.arange(1, 64) / 64.0
    o = np.stack([s, s, np.zeros_like(s)], axis=1)
    t, prim = square.intersect(o, np.tile([0, 0, 1.0], (len(s), 1)))
    np.testing.assert_array_equal(t, 1.0)
    assert set(prim.tolist()) <= {0, 1}
    # Just inside and outside the outer edge x = 1.
    np.testing.assert_array_equal(
        square.occluded([[1 - 1e-5, 0.5, 0], [1 + 1e-5, 0.5, 0]], [[0, 0, 1.0]] * 2),
        [True, False])


def test_many_rays_threads_agree(square):
    """A 400 x 300 grid over [-0.5, 1.5] x [0, 1]: exactly the half with x in (0, 1) hits."""
    x = -0.5 + 2.0 * (np.arange(400) + 0.5) / 400
    y = (np.arange(300) + 0.5) / 300
    xx, yy = np.meshgrid(x, y)
    o = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    d = np.tile([0.0, 0.0, 2.0], (len(o), 1))
    serial = square.occluded(o, d, threads=1)
    np.testing.assert_array_equal(serial, square.occluded(o, d, threads=0))
    np.testing.assert_array_equal(serial, (o[:, 0] > 0) & (o[:, 0] < 1))
    assert serial.sum() == len(o) // 2
    t, prim = square.intersect(o, d, threads=2)
    np.testing.assert_array_equal(t[serial], 0.5)
    off = serial & (np.abs(o[:, 0] - o[:, 1]) > 1e-5)
    np.testing.assert_array_equal(prim[off], np.where(o[off, 0] > o[off, 1], 0, 1))


def test_empty_inputs():
    empty = _hirad.RayCaster(np.zeros((0, 3)), np.zeros((0, 3), int))
    assert not empty.occluded([[0, 0, 0]], [[0, 0, 1]]).any()
    t, prim = _hirad.RayCaster(SQUARE_V, SQUARE_T).intersect(np.zeros((0, 3)), np.zeros((0, 3)))
    assert t.shape == (0,) and prim.shape == (0,)


@pytest.mark.parametrize("vertices, triangles, name", [
    (SQUARE_V[:, :2], SQUARE_T, "vertices"),
    (np.where(np.eye(4, 3, dtype=bool), np.nan, SQUARE_V), SQUARE_T, r"vertices\[0\]"),
    (SQUARE_V, [[0, 1, 4]], r"triangles\[0\]"),
    (SQUARE_V, [[0, 1, 2], [0, -1, 2]], r"triangles\[1\]"),
    (SQUARE_V, [[0, 1, 2.5]], r"triangles\[0\]"),
    (SQUARE_V, [[0, 1]], "triangles"),
    (SQUARE_V, [["a", "b", "c"]], "triangles"),
])
def test_bad_scene(vertices, triangles, name):
    with pytest.raises(ValueError, match=name):
        _hirad.RayCaster(vertices, triangles)


@pytest.mark.parametrize("kwargs, name", [
    ({"origins": [[0, 0, np.nan]]}, r"origins\[0\]"),
    ({"origins": [[0, 0]]}, "origins"),
    ({"directions": [[0, 0, 1], [0, 0, 1]]}, "directions"),
    ({"directions": [[0, 0, 0]]}, r"directions\[0\] is zero"),
    ({"directions": [[0, np.inf, 1]]}, r"directions\[0\]"),
    ({"t_far": np.nan}, "t_far"),
    ({"t_far": [1.0, 2.0]}, "t_far"),
    ({"t_far": -1.0}, "t_far"),
    ({"t_near": -1.0}, "t_near"),
    ({"t_near": np.inf}, "t_near"),
    ({"threads": -1}, "threads"),
])
@pytest.mark.parametrize("method", ["occluded", "intersect"])
def test_bad_rays(square, kwargs, name, method):
    args = {"origins": [[0.5, 0.25, 0.0]], "directions": [[0, 0, 1.0]]}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        getattr(square, method)(**args)
