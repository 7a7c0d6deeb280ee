"""The built module lands in addon/ and exposes the documented API."""

import os

import _hirad

ADDON_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "addon")


def test_module_is_built_into_addon():
    # CMakeLists.txt: LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/addon.
    assert os.path.samefile(os.path.dirname(_hirad.__file__), ADDON_DIR)
    assert os.path.basename(_hirad.__file__).startswith("_hirad")


def test_api_names():
    for name in [
        "Scene",
        "Solver",
        "Cancelled",
        "InvalidInput",
        "load_obj",
        "write_ply",
        "default_settings",
        "point_to_polygon_form_factor",
        "parallel_rectangles_form_factor",
        "perpendicular_rectangles_form_factor",
    ]:
        assert hasattr(_hirad, name), name
    assert issubclass(_hirad.InvalidInput, ValueError)
    for name in ["add_mesh", "num_faces", "num_meshes", "num_vertices", "mesh_range"]:
        assert hasattr(_hirad.Scene, name), name
    for name in [
        "solve",
        "solved",
        "radiosity_at",
        "face_radiosity",
        "vertex_radiosity",
        "stats",
        "settings",
        "elements",
        "links",
    ]:
        assert hasattr(_hirad.Solver, name), name


def test_default_settings_mirror_solver_settings():
    # settings.h defaults.
    assert _hirad.default_settings() == {
        "bf_epsilon": 1e-3,
        "min_area": None,
        "visibility_rays": 16,
        "max_iterations": 100,
        "tolerance": 1e-4,
        "threads": 0,
        "seed": 1,
        "clustering": "auto",
    }
