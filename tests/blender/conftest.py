"""pytest inside Blender: every test starts from an empty factory scene with HiRad enabled
and no solution in the session. Scene builders live in scenes.py."""

import os
import sys

import addon_utils
import bpy
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def enable_addon():
    """Enables `hirad` if factory settings turned it off; returns the module."""
    if not hasattr(bpy.types, "HIRAD_OT_solve"):
        module = addon_utils.enable("hirad", default_set=True)
        assert module is not None, "the add-on 'hirad' did not enable"
    import hirad

    return hirad


@pytest.fixture(autouse=True)
def fresh_scene():
    """An empty scene (no objects, no materials), HiRad enabled, the session cleared."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_addon()
    from hirad.blender.session import SESSION

    SESSION.clear()
    yield bpy.context.scene
    SESSION.clear()
