"""The live mode: hirad.live_mode, hirad.live_step (one timer tick, synchronously: timers never
fire in `blender -b`) and the timer function itself."""

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import bake, ops_lights
from hirad.blender.session import SESSION
from hirad.core import scene_data

FAST = dict(quality="CUSTOM", bf_epsilon=3e-3, visibility_rays=8)


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def painted_room():
    """scenes.box_room lit by its ceiling, hirad_emit on it with one wall quad painted 2.0;
    returns (room, the x- wall's polygons)."""
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "ceiling": scenes.emission_material("Lamp", (1.0, 1.0, 1.0), 1.0),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7))}
    room = scenes.box_room(materials=materials, subdivide=1)
    scenes.add_paint(room)
    wall = scenes.polygons_where(room, 0, 0.0)
    scenes.paint_polygon(room, wall[0], (2.0, 2.0, 2.0))
    return room, wall


def solve(method="AR", paint_on_solve=True):
    set_settings(**FAST, update_method=method, paint_on_solve=paint_on_solve)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    return SESSION.result


def face_error(a, b, result):
    e = result.exported
    areas = scene_data.face_areas(e.vertices, e.face_sizes, e.face_indices)[:, None]
    return float(np.sqrt(np.sum(areas * (a - b) ** 2) / np.sum(areas * b ** 2)))


def light_table():
    return [(l["id"], l["face"], tuple(l["emission"])) for l in SESSION.result.solver.lights()]


@pytest.fixture(autouse=True)
def live_off():
    yield
    ops_lights._stop_live("")


def test_live_step_picks_up_a_paint_change():
    room, wall = painted_room()
    room.data.color_attributes.active_color = room.data.color_attributes["hirad_emit"]
    solve("AR")
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    assert ops_lights.live_running()
    lights = light_table()
    assert bpy.ops.hirad.live_step() == {"FINISHED"}
    assert ops_lights.LIVE.state == "UNCHANGED" and light_table() == lights
    assert bake.ATTRIBUTE not in room.data.attributes  # nothing changed, nothing written

    scenes.paint_polygon(room, wall[0], (3.0, 3.0, 3.0))  # brighter
    scenes.paint_polygon(room, wall[1], (0.0, 1.0, 0.0))  # a new green quad
    assert bpy.ops.hirad.live_step() == {"FINISHED"}
    outcome = ops_lights.LAST_UPDATE["outcome"]
    assert ops_lights.LIVE.state == "UPDATED" and outcome.method.name == "FE"
    assert outcome.sync.counts[:3] == (1, 0, 1)
    # The vertex colors are refreshed (live mode writes them even if never baked) with the
    # new solution, and the user keeps painting hirad_emit.
    values = scenes.color_attribute_values(room.data, bake.ATTRIBUTE)[:, :3]
    np.testing.assert_allclose(values, bake.corner_radiance(SESSION.result, [0])[0],
                               rtol=1e-6, atol=1e-7)
    assert room.data.color_attributes.active_color.name == "hirad_emit"
    live = SESSION.result.solver.face_radiosity().copy()
    # Against the naive solution of the same paint: FE's bound (tests/python/test_dynamic.py).
    naive = solve("NAIVE").solver.face_radiosity()
    error = face_error(live, naive, SESSION.result)
    print(f"live FE against naive: {error:.4f}")
    assert error < 0.05


def test_live_timer_ticks_and_stops_when_stale():
    """The timer callback (what bpy.app.timers runs in the UI) applies changes and asks to run
    again in LIVE_INTERVAL; a stale solve stops it."""
    room, wall = painted_room()
    solve("FE")
    assert bpy.ops.hirad.live_mode() == {"FINISHED"}  # TOGGLE: on
    scenes.paint_polygon(room, wall[2], (1.0, 0.5, 0.0))
    assert ops_lights._live_timer() == ops_lights.LIVE_INTERVAL
    assert ops_lights.LAST_UPDATE["outcome"].sync.added == 1
    assert len(SESSION.result.solver.lights()) == 2

    room.data.vertices[0].co.z += 0.1  # geometry: the solution is stale
    room.data.update()
    scenes.paint_polygon(room, wall[2], (0.0, 0.0, 0.0))
    assert ops_lights._live_timer() is None
    assert not ops_lights.live_running()
    assert "geometry or materials changed" in ops_lights.LIVE.message
    assert len(SESSION.result.solver.lights()) == 2  # nothing applied to the stale solve
    with pytest.raises(RuntimeError, match="live mode stopped: geometry or materials changed"):
        bpy.ops.hirad.live_step()


def test_live_mode_stops_when_the_panel_knows_the_solve_is_stale():
    """The handlers' staleness check (UI timer) sets SESSION.maybe_stale: the next tick stops
    without reading anything."""
    painted_room()
    solve("AR")
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    SESSION.maybe_stale = True
    with pytest.raises(RuntimeError, match="live mode stopped"):
        bpy.ops.hirad.live_step()
    assert not ops_lights.live_running()


def test_live_mode_needs_a_solution_and_stops_on_file_load():
    painted_room()
    with pytest.raises(RuntimeError, match="run HiRad Solve first"):
        bpy.ops.hirad.live_mode(action="START")
    assert not ops_lights.live_running()
    solve("AR")
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    assert bpy.ops.hirad.live_mode() == {"FINISHED"}  # TOGGLE: off
    assert not ops_lights.live_running()
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    bpy.ops.wm.read_homefile(use_empty=True)  # a file load clears the session
    from conftest import enable_addon

    enable_addon()
    with pytest.raises(RuntimeError, match="live mode stopped: no HiRad solution"):
        bpy.ops.hirad.live_step()
    assert not ops_lights.live_running()
