"""Area lights: HiRad's patch radiance matches what Cycles renders for the same light.

A Diffuse BSDF plane (rho = 0.5) under an area light, baked by Cycles as described in the
reference README ("Cycles as a reference"): DIFFUSE with DIRECT + COLOR is the reflected
radiance rho E / pi, into a POINT color attribute. With a single plane there is no indirect
light, so at every vertex Cycles must equal rho L F, F the exact point-to-polygon form factor
of the exported patch and L its exported radiance; and HiRad's own solution must agree.
"""

import math

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import bake
from hirad.blender.export import export_scene
from hirad.blender.session import SESSION
from hirad.core import scene_data

RHO = 0.5
SAMPLES = 128


def cycles_bake_vertices(obj):
    """(V, 3) Cycles' DIFFUSE DIRECT + COLOR bake at obj's vertices (a POINT attribute)."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = SAMPLES
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.sample_clamp_direct = scene.cycles.sample_clamp_indirect = 0.0
    scene.world = scenes.black_world()
    attribute = obj.data.color_attributes.new("cycles", "FLOAT_COLOR", "POINT")
    obj.data.color_attributes.active_color = attribute
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.bake(type="DIFFUSE", pass_filter={"DIRECT", "COLOR"},
                        target="VERTEX_COLORS")
    values = np.empty(len(obj.data.vertices) * 4, np.float32)
    obj.data.color_attributes["cycles"].data.foreach_get("color", values)
    return values.reshape(-1, 4)[:, :3].astype(float)


@pytest.mark.parametrize("shape, size, size_y, rotation", [
    ("SQUARE", 0.5, 0.5, (0.0, 0.0, 0.0)),
    ("RECTANGLE", 0.8, 0.3, (0.3, 0.0, 0.5)),
    ("DISK", 0.6, 0.6, (0.0, 0.0, 0.0)),
])
def test_area_light_matches_cycles(shape, size, size_y, rotation):
    plane = scenes.grid_plane("Plane", size=2.0, cuts=8,
                              material=scenes.diffuse_material("Grey", (RHO, RHO, RHO)))
    scenes.area_light(shape=shape, size=size, size_y=size_y, energy=20.0,
                      color=(1.0, 0.8, 0.6), location=(0.2, -0.1, 1.0), rotation=rotation)
    exported = export_scene(bpy.context)
    light = scene_data.chunk_of(exported, "Area", kind="AREA_LIGHT")
    c0, c1 = (int(o) for o in exported.corner_offsets[exported.chunk_faces[light:light + 2]])
    polygon = exported.vertices[exported.face_indices[c0:c1]]
    radiance = exported.emission[exported.chunk_faces[light]]
    hirad = scene_data.native_module()
    co = np.array([v.co[:] for v in plane.data.vertices], float)
    form_factor = np.array([hirad.point_to_polygon_form_factor(p, (0, 0, 1), polygon)
                            for p in co])
    analytic = RHO * form_factor[:, None] * radiance

    cycles = cycles_bake_vertices(plane)
    # Cycles' Monte Carlo noise at 128 samples is ~0.1%; a DISK is a 32-gon of equal area.
    rel = np.linalg.norm(cycles - analytic) / np.linalg.norm(analytic)
    print(f"{shape}: relative L2 (Cycles vs rho L F) = {rel:.4%}")
    assert rel < 0.01

    # HiRad's own solution at the same points (corner values of the baked attribute): the
    # bake gathers at each corner, so the direct light is the point form factor's whatever
    # the mesh, and HiRad agrees with Cycles to Cycles' noise at both bf_epsilon (measured
    # 0.05%; the elements' own values were 2.8 / 2.8 / 5.3% off at 1e-4).
    loop_vertex = np.array([loop.vertex_index for loop in plane.data.loops])
    errors = []
    for epsilon in (1e-4, 1e-5):
        props = bpy.context.scene.hirad
        props.quality, props.bf_epsilon, props.visibility_rays = "CUSTOM", epsilon, 16
        assert bpy.ops.hirad.solve() == {"FINISHED"}
        assert bpy.ops.hirad.bake_vertex_colors() == {"FINISHED"}
        corners = scenes.color_attribute_values(plane.data, bake.ATTRIBUTE)[:, :3]
        errors.append(np.linalg.norm(corners - cycles[loop_vertex])
                      / np.linalg.norm(cycles[loop_vertex]))
        print(f"{shape}: bf_epsilon {epsilon}: relative L2 (HiRad vs Cycles) = "
              f"{errors[-1]:.4%}, {SESSION.result.stats['elements']} elements")
    assert max(errors) < 0.005


def test_radiance_formula_against_the_power():
    """Independent of Cycles: a patch of radiance L emits pi L A. Before Blender 4.0 Cycles
    renders L = P / (4 A), so pi L A = (pi / 4) P; since 4.0 a light's Power is its radiant
    flux, L = P / (pi A), so pi L A = P."""
    light = scenes.area_light(shape="ELLIPSE", size=0.7, size_y=0.2, energy=12.0)
    exported = export_scene(bpy.context)
    area = scene_data.face_areas(exported.vertices, exported.face_sizes,
                                 exported.face_indices)[0]
    assert area == pytest.approx(math.pi / 4 * 0.7 * 0.2, rel=1e-6)  # float32 sizes
    emitted = math.pi * exported.emission[0, 0] * area
    share = 1.0 if bpy.app.version >= (4, 0, 0) else math.pi / 4
    assert emitted == pytest.approx(share * light.data.energy, rel=1e-6)
