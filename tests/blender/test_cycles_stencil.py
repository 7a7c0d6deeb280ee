"""The reference tooling's stencil (tools/cycles_reference.py, add_painted_lights): Cycles gets
a render copy of the stencil just in front of its surface, which shadows the surface there, so
the copy must reflect as that surface does; HiRad's stencil is a light on the face, whose
reflectance is the face's under it too.

Two parallel plates facing each other 25 cm apart (a wall with a two-pane stencil, and a
receiver), nothing else, a black world: the receiver's reflected light is the panes' direct
light plus what the wall and the panes send back of the receiver's own light. A copy that
did not reflect (its Diffuse BSDF black, as it was while the surface search's ray, started in
the stencil's plane, hit the stencil itself) leaves the panes' part of that out: HiRad / Cycles
was 1.20 on the receiver with both panes facing it, 2.40 with one pane wound the other way
(the copy was not turned to face the way its surface faces either); 0.99 now.
"""

import os
import sys

import bpy
import numpy as np
import pytest
import scenes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))

import cycles_reference  # noqa: E402  (tools/, put on the path above)

WALL_COLOR = (0.8, 0.7, 0.6)
RECEIVER_COLOR = (0.8, 0.8, 0.8)
GAP = 5e-4  # m: the stencil in front of the wall, as blend_samples' window stencil
SAMPLES = 512
PROBE_CUTS = 16


def plates():
    """The wall (y = 0, facing +y) with a stencil of two panes (one of each winding) GAP in
    front of it, and the receiver (y = 0.25, facing -y). Returns (wall, receiver, stencil)."""
    wall = scenes.quad_object("Wall", [(-0.5, 0, 0), (-0.5, 0, 1), (0.5, 0, 1), (0.5, 0, 0)])
    wall.data.materials.append(scenes.diffuse_material("WallWhite", WALL_COLOR))
    receiver = scenes.quad_object("Receiver", [(-0.5, 0.25, 0), (0.5, 0.25, 0),
                                               (0.5, 0.25, 1), (-0.5, 0.25, 1)])
    receiver.data.materials.append(scenes.diffuse_material("Grey", RECEIVER_COLOR))
    mesh = bpy.data.meshes.new("Window")
    mesh.from_pydata([(-0.3, GAP, 0.2), (-0.02, GAP, 0.2), (-0.02, GAP, 0.8), (-0.3, GAP, 0.8),
                      (0.02, GAP, 0.2), (0.3, GAP, 0.2), (0.3, GAP, 0.8), (0.02, GAP, 0.8)],
                     [], [(0, 1, 2, 3), (4, 7, 6, 5)])
    mesh.update()
    stencil = scenes.link(bpy.data.objects.new("Window", mesh))
    stencil.hirad.is_stencil = True
    stencil.hirad.stencil_color = (1.0, 0.9, 0.8)
    stencil.hirad.stencil_strength = 5.0
    stencil.hide_render = True
    return wall, receiver, stencil


def test_the_stencil_copy_faces_and_reflects_as_its_surface():
    wall, _, stencil = plates()
    made, materials = cycles_reference.add_painted_lights(bpy.context)
    (copy,) = made
    assert copy.hirad.exclude
    normals = np.array([p.normal[:] for p in copy.data.polygons])
    np.testing.assert_allclose(normals, [[0, 1, 0], [0, 1, 0]], atol=1e-6)
    for polygon in copy.data.polygons:
        material = copy.data.materials[polygon.material_index]
        assert material in materials
        nodes = material.node_tree.nodes
        (diffuse,) = [n for n in nodes if n.type == "BSDF_DIFFUSE"]
        np.testing.assert_allclose(diffuse.inputs["Color"].default_value[:3], WALL_COLOR,
                                   rtol=1e-6)
        (emission,) = [n for n in nodes if n.type == "EMISSION"]
        rgb = emission.inputs["Color"].links[0].from_node
        np.testing.assert_allclose(rgb.outputs[0].default_value[:3], (1.0, 0.9, 0.8),
                                   rtol=1e-6)
    # The original (one pane of each winding) is left as it was.
    assert [round(p.normal[1]) for p in stencil.data.polygons] == [-1, 1]


def test_a_stencil_on_no_surface_is_refused():
    plates()
    far = scenes.quad_object("Far", [(0, 0.1, 0.2), (0.1, 0.1, 0.2), (0.1, 0.1, 0.3),
                                     (0, 0.1, 0.3)])
    far.hirad.is_stencil = True
    with pytest.raises(ValueError, match="stencil 'Far' polygon 0: no surface"):
        cycles_reference.add_painted_lights(bpy.context)


def test_the_receiver_of_a_stencil_gets_from_cycles_what_hirad_gives():
    """HiRad (NAIVE, final gather) against a Cycles bake of the receiver's reflected radiance
    B - E at a probe grid's interior points: the receiver's power within 2%, and its relative
    L2 within 4% (512 samples)."""
    import make_validation
    from hirad.blender import paint_read
    from hirad.blender.session import SESSION
    from hirad.core import scene_data, validation

    plates()
    bpy.context.scene.hirad.paint_on_solve = False
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.update_lights(method="NAIVE") == {"FINISHED"}
    result = SESSION.result
    exported = result.exported
    lights = paint_read.paint_lights(paint_read.read_paint(bpy.context, exported), exported)
    assert len(lights) == 2
    made, _ = cycles_reference.add_painted_lights(bpy.context)
    probe = cycles_reference.ProbeGrid(result, n=PROBE_CUTS, keep=made)
    cycles = probe.bake_cycles(SAMPLES)
    receiver = int(exported.chunk_faces[scene_data.chunk_of(exported, "Receiver")])
    on = probe.interior & (probe.face_id == receiver)
    hirad = make_validation.hirad_reflected(result, lights, probe.face_id[on],
                                            probe.points[on], gather=True)
    comparison = validation.compare(hirad, cycles[on], probe.weight[on], probe.face_id[on])
    print(f"\nreceiver: HiRad / Cycles power {comparison.power:.4f}, rel. L2 "
          f"{comparison.rel_l2:.2%} ({int(on.sum())} points, {SAMPLES} samples)")
    assert abs(comparison.power - 1.0) < 0.02
    assert comparison.rel_l2 < 0.04
