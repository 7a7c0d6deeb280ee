"""addon/core without Blender: it imports no bpy (checked in a clean subprocess), and its
geometry, settings and scene helpers give the numbers they document."""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import _hirad
from core import scene_data, settings
from core.scene_data import FaceSource, SceneBuilder, SceneError

ADDON = os.path.join(os.path.dirname(__file__), "..", "..", "addon")

BLOCK_BPY = textwrap.dedent("""
    import importlib, importlib.abc, pkgutil, sys
    blocked = []

    class BlockBlender(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("bpy", "bmesh", "mathutils", "addon_utils"):
                blocked.append(name)
                raise ImportError(f"{name} is blocked: addon/core must not import Blender")
            return None

    sys.meta_path.insert(0, BlockBlender())
    import core
    names = [m.name for m in pkgutil.iter_modules(core.__path__, "core.")]
    for name in names:
        importlib.import_module(name)
    assert not blocked, blocked
    assert not any(m.split(".")[0] == "bpy" for m in sys.modules)
    print(len(names), "modules:", " ".join(sorted(names)))
""")


def test_core_imports_without_blender():
    """Every module of addon/core imports in a Python where bpy cannot be imported."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(ADDON))
    run = subprocess.run([sys.executable, "-c", BLOCK_BPY], env=env, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    count = int(run.stdout.split()[0])
    expected = sorted(f[:-3] for f in os.listdir(os.path.join(ADDON, "core"))
                      if f.endswith(".py") and f != "__init__.py")
    assert count == len(expected) >= 2
    assert "core.scene_data" in run.stdout and "core.settings" in run.stdout


# --- settings -------------------------------------------------------------------------------


def test_presets_and_custom_settings():
    custom = settings.SolverSettings(bf_epsilon=0.05, min_area=0.01, visibility_rays=2,
                                     threads=1, seed=9)
    draft = settings.resolve_settings(settings.Quality.DRAFT, custom)
    assert (draft.bf_epsilon, draft.visibility_rays) == (1e-2, 4)
    assert (draft.min_area, draft.threads, draft.seed) == (0.01, 1, 9)  # the user's
    assert settings.resolve_settings(settings.Quality.CUSTOM, custom) is custom
    assert [settings.PRESETS[q].bf_epsilon for q in
            (settings.Quality.DRAFT, settings.Quality.MEDIUM, settings.Quality.HIGH)] == \
        sorted([1e-2, 3e-3, 1e-3], reverse=True)


def test_solver_kwargs_build_a_solver():
    """The dataclass's kwargs are exactly the module's settings (same names, same values)."""
    chosen = settings.SolverSettings(bf_epsilon=2e-3, min_area=None, visibility_rays=8,
                                     max_iterations=50, tolerance=1e-5, threads=1, seed=3)
    solver = _hirad.Solver(_hirad.Scene(), **chosen.solver_kwargs())
    assert solver.settings() == chosen.solver_kwargs()
    assert set(chosen.solver_kwargs()) == set(_hirad.default_settings())


def test_settings_validation():
    with pytest.raises(ValueError, match="bf_epsilon"):
        settings.SolverSettings(bf_epsilon=-1.0)
    with pytest.raises(ValueError, match="min_area"):
        settings.SolverSettings(min_area=0.0)
    assert settings.min_area_or_auto(0.0) is None and settings.min_area_or_auto(0.5) == 0.5
    assert settings.UpdateMethod.from_blender("FE").value == "fe"
    with pytest.raises(ValueError, match="AR, FE, NAIVE"):
        settings.UpdateMethod.from_blender("fast")
    with pytest.raises(ValueError, match="resolution"):
        settings.LightmapSettings(resolution=0)


# --- geometry -------------------------------------------------------------------------------


def test_gather_corners_out_of_order_loops():
    """Polygons whose loops are not stored in polygon order still give their own corners."""
    loop_vertex = np.array([4, 5, 6, 0, 1, 2, 3])  # polygon 1's loops first
    sizes, indices, corner_loop = scene_data.gather_corners([3, 0], [4, 3], loop_vertex)
    assert sizes.tolist() == [4, 3]
    assert indices.tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert corner_loop.tolist() == [3, 4, 5, 6, 0, 1, 2]


def test_reverse_winding():
    assert scene_data.reverse_winding([3, 4], np.arange(7)).tolist() == [2, 1, 0, 6, 5, 4, 3]


def test_face_areas_and_normals():
    vertices = np.array([[0, 0, 0], [2, 0, 0], [2, 3, 0], [0, 3, 0], [0, 0, 1]], float)
    sizes, indices = np.array([4, 3]), np.array([0, 1, 2, 3, 0, 4, 1])
    vector = scene_data.face_vector_areas(vertices, sizes, indices)
    np.testing.assert_allclose(vector, [[0, 0, 6], [0, 1, 0]])  # 2 x 3 quad; 2 x 1 / 2 tri
    np.testing.assert_allclose(scene_data.longest_edges(vertices, sizes, indices),
                               [3.0, math.sqrt(5)])


def test_degenerate_faces():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [1e-9, 1e-9, 0]], float)
    sizes, indices = np.array([3, 3, 3]), np.array([0, 1, 2, 0, 1, 3, 0, 1, 4])
    # A proper triangle; three collinear points; area 5e-10 vs edge^2 = 1: above 1e-12.
    assert scene_data.degenerate_faces(vertices, sizes, indices).tolist() == [False, True,
                                                                              False]


def test_nudged_corners_move_toward_the_centroid():
    vertices = np.array([[0, 0, 0], [3, 0, 0], [0, 3, 0]], float)
    points = scene_data.nudged_corner_points(vertices, [3], [0, 1, 2], nudge=0.1)
    np.testing.assert_allclose(points, vertices + 0.1 * ([1, 1, 0] - vertices))


# --- area lights ----------------------------------------------------------------------------


@pytest.mark.parametrize("shape, sx, sy, area", [
    ("SQUARE", 0.5, 9.0, 0.25), ("RECTANGLE", 0.5, 2.0, 1.0),
    ("DISK", 2.0, 9.0, math.pi), ("ELLIPSE", 2.0, 1.0, math.pi / 2)])
def test_area_light_polygon(shape, sx, sy, area):
    """Right-hand normal -Z (the side Blender's area lights emit to), Cycles' area."""
    polygon = scene_data.area_light_polygon(shape, sx, sy)
    vector = scene_data.face_vector_areas(polygon, [len(polygon)], np.arange(len(polygon)))[0]
    np.testing.assert_allclose(vector, [0, 0, -area], rtol=1e-12, atol=1e-15)
    assert scene_data.area_light_area(shape, sx, sy, np.eye(4)) == pytest.approx(area)


def test_area_light_area_follows_object_scale():
    matrix = np.diag([2.0, 3.0, 5.0, 1.0])
    assert scene_data.area_light_area("RECTANGLE", 1.0, 2.0, matrix) == pytest.approx(12.0)


def test_area_light_radiance():
    """Cycles: L = color x P x 2^exposure / (4 A); unnormalised lights skip the 1 / A."""
    np.testing.assert_allclose(scene_data.area_light_radiance((1, 0.5, 0), 10.0, 0.25),
                               [10.0, 5.0, 0.0])
    np.testing.assert_allclose(scene_data.area_light_radiance((1, 1, 1), 10.0, 0.25,
                                                              exposure=1.0), [20.0] * 3)
    np.testing.assert_allclose(scene_data.area_light_radiance((1, 1, 1), 10.0, 0.25,
                                                              normalize=False), [2.5] * 3)


# --- colors ---------------------------------------------------------------------------------


def test_srgb_average():
    pixels = np.array([[0.5, 0.0, 1.0, 1.0], [0.5, 1.0, 1.0, 0.0]])
    half = ((0.5 + 0.055) / 1.055) ** 2.4  # IEC 61966-2-1
    np.testing.assert_allclose(scene_data.average_image_color(pixels, srgb=True),
                               [half, 0.5, 1.0])
    np.testing.assert_allclose(scene_data.average_image_color(pixels, srgb=False),
                               [0.5, 0.5, 1.0])


# --- the exported scene ---------------------------------------------------------------------


def box_builder(rho=0.5, emission=1.0, size=(2.0, 3.0, 4.0)):
    """A closed box as one chunk, faces lit inside, every face emitting `emission`."""
    sx, sy, sz = size
    corners = np.array([[x, y, z] for x in (0, sx) for y in (0, sy) for z in (0, sz)], float)
    # Inward-facing quads (counter-clockwise seen from inside).
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2],
             [1, 3, 7, 5]]
    builder = SceneBuilder()
    builder.add_chunk(FaceSource("Box", "MESH", np.eye(4), "Box", True), corners, [4] * 6,
                      np.ravel(quads), np.full((6, 3), rho), np.full((6, 3), emission),
                      np.arange(6), np.arange(24))
    return builder


def test_builder_concatenates_chunks():
    builder = box_builder()
    builder.add_chunk(FaceSource("Tri", "MESH", np.eye(4)), [[0, 0, 1], [1, 0, 1], [0, 1, 1]],
                      [3], [0, 1, 2], [[1.5, 0.2, -1]], [[-1, 0, 2]], [0], [2, 0, 1])
    scene = builder.build()
    assert scene.num_faces == 7 and scene.chunk_faces.tolist() == [0, 6, 7]
    assert scene.face_indices[-3:].tolist() == [8, 9, 10]  # shifted by the box's 8 vertices
    np.testing.assert_allclose(scene.reflectance[-1], [0.999, 0.2, 0.0])  # clamped to [0, 1)
    np.testing.assert_allclose(scene.emission[-1], [0.0, 0.0, 2.0])
    assert scene.face_chunk.tolist() == [0] * 6 + [1]
    assert scene_data.chunk_of(scene, "Tri") == 1 and scene_data.chunk_of(scene, "X") is None


def test_builder_rejects_non_finite_vertices():
    builder = SceneBuilder()
    with pytest.raises(SceneError, match="'Bad': vertex 1 has a non-finite"):
        builder.add_chunk(FaceSource("Bad", "MESH", np.eye(4)), [[0, 0, 0], [np.nan, 0, 0],
                                                                  [0, 1, 0]],
                          [3], [0, 1, 2], [[0.5] * 3], [[0.0] * 3], [0], [0, 1, 2])


def test_check_scene_messages():
    with pytest.raises(SceneError, match="nothing to light"):
        scene_data.check_scene(SceneBuilder().build())
    dark = box_builder(emission=0.0).build()
    with pytest.raises(SceneError, match="no emitters"):
        scene_data.check_scene(dark)
    assert scene_data.check_scene(dark, extra_emitters=True) == []


def test_native_scene_solves_the_furnace():
    """One chunk -> one `_hirad` mesh; the closed box gives B = E / (1 - rho) (rtol of
    tests/python/test_closed_box.py)."""
    scene = box_builder(rho=0.5, emission=1.0).build()
    native = scene_data.make_native_scene(scene, _hirad)
    assert (native.num_meshes, native.num_faces) == (1, 6)
    solver = _hirad.Solver(native, **settings.PRESETS[settings.Quality.DRAFT].solver_kwargs())
    solver.solve()
    np.testing.assert_allclose(solver.face_radiosity(), 2.0, rtol=0.01)


def test_content_hash():
    first = box_builder().build()
    assert first.content_hash() == box_builder().build().content_hash()
    assert first.content_hash() != box_builder(rho=0.4).build().content_hash()
    assert first.content_hash() != box_builder(size=(2, 3, 4.5)).build().content_hash()


def test_describe_changes_names_what_changed():
    def scene(rho=0.5, size=(2.0, 3.0, 4.0), light=1.0, tri=True):
        builder = box_builder(rho=rho, size=size)
        if tri:
            builder.add_chunk(FaceSource("Tri", "MESH", np.eye(4)),
                              [[0, 0, 1], [1, 0, 1], [0, 1, 1]], [3], [0, 1, 2],
                              [[0.5, 0.5, 0.5]], [[0, 0, 0]], [0], [0, 1, 2])
        builder.add_chunk(FaceSource("Area", "AREA_LIGHT", np.eye(4)),
                          [[0, 0, 2], [1, 0, 2], [1, 1, 2]], [3], [0, 1, 2], [[0, 0, 0]],
                          [[light] * 3], [-1], [-1, -1, -1])
        return builder.build()

    base = scene()
    assert scene_data.describe_changes(base, scene()) == ""
    assert scene_data.describe_changes(base, scene(rho=0.4)) == "'Box' material changed"
    assert scene_data.describe_changes(base, scene(size=(2, 3, 5))) == "'Box' moved or edited"
    assert scene_data.describe_changes(base, scene(light=2.0)) == "'Area' light changed"
    assert scene_data.describe_changes(base, scene(tri=False)) == "'Tri' removed"
    assert scene_data.describe_changes(scene(tri=False), base) == "'Tri' added"
    both = scene_data.describe_changes(base, scene(rho=0.4, light=2.0, tri=False), limit=2)
    assert both == "'Box' material changed, 'Area' light changed, 1 more"
