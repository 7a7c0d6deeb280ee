"""Bad input raises ValueError naming what is wrong; nothing aborts the process.

Message formats: native/src/scene.cpp ("add_mesh: face 3: reflectance ... outside [0, 1)",
"add_mesh: vertex 5: non-finite coordinate ..."), native/src/settings.cpp ("setting
bf_epsilon = -1: must be >= 0") and native/python/module.cpp (shapes, dtypes).
"""

import numpy as np
import pytest

import _hirad

# Two triangles on 4 vertices, lit toward +z.
V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
SIZES = np.array([3, 3])
INDICES = np.array([0, 1, 2, 0, 2, 3])
RHO = np.full((2, 3), 0.5)
EM = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])


def add(scene=None, vertices=V, sizes=SIZES, indices=INDICES, rho=RHO, emission=EM):
    scene = scene or _hirad.Scene()
    return scene.add_mesh(vertices, sizes, indices, rho, emission)


def with_value(array, index, value, dtype=float):
    a = np.array(array, dtype=dtype)
    a[index] = value
    return a


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(vertices=np.zeros((4, 2))), r"vertices must have shape \(V, 3\), got \(4, 2\)"),
        (dict(vertices=np.zeros(12)), r"vertices must have shape \(V, 3\), got \(12,\)"),
        (dict(vertices=[["a", "b", "c"]] * 4), "vertices"),
        (dict(vertices=V.astype(complex)), "vertices must hold real numbers"),
        (dict(vertices=V.astype(object)), "vertices must hold real numbers"),
        (dict(vertices=[[0, 0, 0], [1, 0], [1, 1, 0], [0, 1, 0]]), "vertices"),
        (dict(vertices=None), "vertices"),
        (dict(vertices=with_value(V, (2, 1), np.nan)), "vertex 2: non-finite"),
        (dict(vertices=with_value(V, (3, 0), np.inf)), "vertex 3: non-finite"),
        (dict(sizes=[[3, 3]]), "face_sizes must be one-dimensional"),
        (dict(sizes=[3.5, 2.5]), r"face_sizes\[0\] = 3.5 is not an integer"),
        (dict(sizes=["3", "3"]), "face_sizes must hold real numbers"),
        (dict(sizes=[2, 4]), "face 0: size 2 is below 3"),
        (dict(sizes=[3, 4]), "face_indices has 6 entries but face_sizes sum to 7"),
        (dict(indices=[0, 1, 2, 0, 2]), "face_indices has 5 entries but face_sizes sum to 6"),
        (dict(indices=[0, 1, 2, 0, 2, 9]), "face 1: corner 2 has vertex index 9 outside"),
        (dict(indices=[0, 1, 2, 0, -1, 3]), "face 1: corner 1 has vertex index -1"),
        (dict(indices=[0, 1, 2, 0, 2, 2**40]), r"face_indices\[5\].*does not fit"),
        (dict(indices=[0, 1, 2, 0, 2, 3.2]), r"face_indices\[5\] = 3.2 is not an integer"),
        (dict(rho=np.full((3, 3), 0.5)), r"reflectance must have shape \(F = 2, 3\), got \(3, 3\)"),
        (dict(rho=np.full(3, 0.5)), r"reflectance must have shape \(F = 2, 3\), got \(3,\)"),
        (dict(rho=with_value(RHO, (1, 2), 1.0)), r"face 1: reflectance .* outside \[0, 1\)"),
        (dict(rho=with_value(RHO, (0, 0), -0.1)), r"face 0: reflectance"),
        (dict(rho=with_value(RHO, (1, 1), np.nan)), r"face 1: reflectance"),
        (dict(rho=RHO.astype(complex)), "reflectance must hold real numbers"),
        (dict(emission=with_value(EM, (1, 0), -1.0)), "face 1: emission"),
        (dict(emission=with_value(EM, (0, 2), np.inf)), "face 0: emission"),
        (dict(emission=np.ones((2, 4))), r"emission must have shape \(F = 2, 3\), got \(2, 4\)"),
    ],
)
def test_add_mesh_rejects(kwargs, match):
    scene = _hirad.Scene()
    add(scene)  # one good mesh first: a failed add leaves the scene unchanged
    with pytest.raises(ValueError, match=match):
        add(scene, **kwargs)
    assert (scene.num_meshes, scene.num_faces, scene.num_vertices) == (1, 2, 4)


def test_add_mesh_accepts_lists_ints_and_integral_floats():
    scene = _hirad.Scene()
    assert add(scene, vertices=V.astype(int).tolist(), sizes=[3.0, 3.0], emission=None) == 0
    assert add(scene, indices=INDICES.astype(np.uint8), rho=RHO.astype(np.float32)) == 2
    assert scene.mesh_range(1) == {"first_vertex": 4, "num_vertices": 4, "first_face": 2,
                                   "num_faces": 2}
    assert scene.mesh_of_face(3) == 1
    np.testing.assert_array_equal(scene.bounds_max(), [1, 1, 0])


def test_scene_index_errors():
    scene = _hirad.Scene()
    add(scene)
    with pytest.raises(ValueError, match="mesh 1 outside"):
        scene.mesh_range(1)
    with pytest.raises(ValueError, match="mesh -1 outside"):
        scene.mesh_range(-1)
    with pytest.raises(ValueError, match="face 2 outside"):
        scene.mesh_of_face(2)


@pytest.mark.parametrize(
    "settings, match",
    [
        (dict(bf_epsilon=-1), "bf_epsilon"),
        (dict(bf_epsilon=float("nan")), "bf_epsilon must be finite"),
        (dict(bf_epsilon="0.1"), "bf_epsilon must be a real number"),
        (dict(bf_epsilon=1j), "bf_epsilon must be a real number"),
        (dict(bf_epsilon=[1e-3]), "bf_epsilon must be a number"),
        (dict(min_area=0), "min_area .* must be > 0"),
        (dict(min_area=-1.0), "min_area .* must be > 0"),
        (dict(min_area=float("inf")), "min_area must be finite"),
        (dict(visibility_rays=2.5), "visibility_rays must be an integer"),
        (dict(visibility_rays=-1), "visibility_rays"),
        (dict(visibility_rays=5000), "visibility_rays"),
        (dict(visibility_rays="16"), "visibility_rays must be an integer"),
        (dict(max_iterations=0), "max_iterations"),
        (dict(max_iterations=2**40), "max_iterations .* out of range"),
        (dict(tolerance=0), "tolerance"),
        (dict(tolerance=1), "tolerance"),
        (dict(threads=-1), "threads"),
        (dict(threads=1.5), "threads must be an integer"),
        (dict(seed=-1), "seed must be >= 0"),
        (dict(seed=1.5), "seed must be an integer"),
        (dict(seed=2**64), "seed .* does not fit"),
        (dict(clustering="on"), "clustering .* must be True, False or 'auto'"),
        (dict(clustering=1), "clustering .* must be True, False or 'auto'"),
        (dict(bf_epsilonn=1e-3), "unknown setting 'bf_epsilonn'"),
    ],
)
def test_solver_settings_rejected(settings, match):
    scene = _hirad.Scene()
    add(scene)
    with pytest.raises(ValueError, match=match):
        _hirad.Solver(scene, **settings)


def test_solver_settings_accepted():
    scene = _hirad.Scene()
    add(scene)
    s = _hirad.Solver(scene, bf_epsilon=0, min_area=None, visibility_rays=16.0,
                      max_iterations=np.int64(5), tolerance=np.float32(1e-3), threads=1,
                      seed=2**64 - 1, clustering=True)
    assert s.settings() == {"bf_epsilon": 0.0, "min_area": None, "visibility_rays": 16,
                            "max_iterations": 5, "tolerance": pytest.approx(1e-3),
                            "threads": 1, "seed": 2**64 - 1, "clustering": True}
    # The settings dict rebuilds an equal solver.
    assert _hirad.Solver(scene, **s.settings()).settings() == s.settings()
    with pytest.raises(TypeError):
        _hirad.Solver(scene, 1e-3)  # settings are keyword-only
    with pytest.raises(TypeError):
        _hirad.Solver(None)


@pytest.fixture
def solved():
    scene = _hirad.Scene()
    add(scene)
    s = _hirad.Solver(scene)
    s.solve()
    return s


def test_query_before_solve_raises():
    scene = _hirad.Scene()
    add(scene)
    s = _hirad.Solver(scene)
    assert not s.solved
    with pytest.raises(RuntimeError, match=r"solve\(\) first"):
        s.face_radiosity()
    with pytest.raises(RuntimeError, match=r"solve\(\) first"):
        s.radiosity_at([0], [[0.5, 0.2, 0]])
    with pytest.raises(RuntimeError, match=r"solve\(\) first"):
        s.vertex_radiosity(0)


@pytest.mark.parametrize(
    "ids, points, match",
    [
        ([0, 7], [[0, 0, 0], [0, 0, 0]], r"face_ids\[1\]: face 7 outside \[0, 2\)"),
        ([-1], [[0, 0, 0]], r"face_ids\[0\]: face -1 outside"),
        ([0], [[0, np.nan, 0]], r"points\[0\] is not finite"),
        ([0], [[0, 0, np.inf]], r"points\[0\] is not finite"),
        ([0, 1], [[0, 0, 0]], "face_ids has 2 entries but points has 1 rows"),
        ([0], [[0, 0]], r"points must have shape \(K, 3\), got \(1, 2\)"),
        ([0.5], [[0, 0, 0]], "face_ids.* is not an integer"),
        (["a"], [[0, 0, 0]], "face_ids must hold real numbers"),
    ],
)
def test_radiosity_at_rejects(solved, ids, points, match):
    with pytest.raises(ValueError, match=match):
        solved.radiosity_at(ids, points)


def test_radiosity_at_shapes(solved):
    assert solved.radiosity_at(np.zeros(0, int), np.zeros((0, 3))).shape == (0, 3)
    # One face id for all points.
    b = solved.radiosity_at(0, [[0.5, 0.2, 0], [0.7, 0.1, 0]])
    assert b.shape == (2, 3) and b.dtype == np.float64


@pytest.mark.parametrize("mesh, match", [(1, "mesh 1 outside"), (-1, "mesh -1 outside"),
                                         (0.5, "mesh must be an integer")])
def test_vertex_radiosity_rejects(solved, mesh, match):
    with pytest.raises(ValueError, match=match):
        solved.vertex_radiosity(mesh)


def test_form_factor_functions_reject():
    with pytest.raises(ValueError, match="a must be > 0"):
        _hirad.parallel_rectangles_form_factor(-1, 1, 1)
    with pytest.raises(ValueError, match="c must be finite"):
        _hirad.parallel_rectangles_form_factor(1, 1, np.nan)
    with pytest.raises(ValueError, match="h must be > 0"):
        _hirad.perpendicular_rectangles_form_factor(1, 1, 0)
    with pytest.raises(ValueError, match="polygon needs >= 3 corners"):
        _hirad.point_to_polygon_form_factor([0, 0, 0], [0, 0, 1], [[0, 0, 1], [1, 0, 1]])
    with pytest.raises(ValueError, match="nonzero normal"):
        _hirad.point_to_polygon_form_factor([0, 0, 0], [0, 0, 0], V + [0, 0, 1])
    with pytest.raises(ValueError, match=r"x must have shape \(3,\)"):
        _hirad.point_to_polygon_form_factor([0, 0], [0, 0, 1], V + [0, 0, 1])


def test_load_obj_errors(tmp_path):
    with pytest.raises(ValueError, match="cannot read OBJ"):
        _hirad.load_obj(tmp_path / "missing.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
    with pytest.raises(ValueError, match="bad.obj"):
        _hirad.load_obj(str(bad))
    with pytest.raises(ValueError, match="path"):
        _hirad.load_obj(42)
