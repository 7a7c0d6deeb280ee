"""The README's main job inside headless Blender (run by tools/demo.sh):

    blender -b --factory-startup --python-exit-code 1 blend_samples/cornell_box.blend \
        -P tools/demo_blender.py -- --out out [--samples N] [--resolution N]

On the Cornell sample: the base solve (the ceiling light), then the painted lights (the
window stencil and the blob mask on the back wall) applied by NAIVE, AR and FE, each from the
same base solution. Prints the timing table: seconds of the update (wall clock of
hirad.update_lights, and the solver's own time), elements and links, and the error of each
method against NAIVE: the relative L2 of radiosity_at over area-weighted points on every
face ("all") and on the faces without a light ("others"), the metrics of bench_dynamic, and
of the reflected radiance B - E on those faces ("reflect.": without the lamp's emission,
which "others" includes and which dominates its norm), and the same with both sides
final-gathered at the points ("gathered": radiosity_at(..., gather=True)); and, for each method,
the error of its final-gathered reflected light against the stored converged Cycles reference
of this state (tests/data/validation/cornell_painted.npz, docs/validation.md: the relative L2
of B - E at its probe points outside the 3 cm band around the lights' edges; "Cycles").

Pictures in --out (Cycles, CPU):
- cornell_<method>.png: the baked lightmaps rendered by Cycles (each surface emits its
  lightmap, so the picture shows HiRad's radiance as is), one per method;
- cornell_methods.png: NAIVE | AR | FE side by side;
- cornell_cycles_vs_hirad.png: Cycles path-traced (the scene with the painted lights given to
  Cycles, tools/cycles_reference.add_painted_lights) | HiRad AR | 4 x |difference| of their
  5 x 5 pixel means (the mean tames Cycles' noise).
Falls back to vertex colors (hirad_radiosity) when hirad.bake_lightmaps is not registered.
"""

import argparse
import os
import sys
import time

import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import cycles_reference  # noqa: E402  (tools/, this folder)
import make_validation  # noqa: E402  (tools/: the stored Cycles references)

METHODS = ("NAIVE", "AR", "FE")
EXPOSURE = 1.0  # stops, for the pictures


def enable_addon():
    import addon_utils

    if not hasattr(bpy.types, "HIRAD_OT_solve"):
        if addon_utils.enable("hirad", default_set=False) is None:
            raise SystemExit("demo_blender.py: the add-on 'hirad' is not installed (set "
                             "BLENDER_USER_SCRIPTS to a folder with addons/hirad)")


def has_operator(idname):
    group, name = idname.split(".")
    return hasattr(bpy.types, f"{group.upper()}_OT_{name}")


def reopen(path, resolution):
    """Opens the sample afresh, pictures of resolution^2 pixels, its HiRad preview off;
    scene.hirad with painted lights off at solve time (update_lights applies them)."""
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    props = scene.hirad
    if props.preview_active:  # the samples open with it: Cycles must see the user's materials
        bpy.ops.hirad.preview()
    if hasattr(props, "paint_on_solve"):
        props.paint_on_solve = False
    return props


def timed(operator, **kwargs):
    start = time.perf_counter()
    result = operator(**kwargs)
    if "FINISHED" not in result:
        raise RuntimeError(f"{operator} returned {result}")
    return time.perf_counter() - start


# --- pictures ------------------------------------------------------------------------------


def render_linear(path, samples, bounces):
    """Renders the scene's camera with Cycles to OpenEXR `path`; (H, W, 3) linear radiance,
    row 0 at the bottom."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = scene.cycles.diffuse_bounces = bounces
    scene.cycles.sample_clamp_direct = scene.cycles.sample_clamp_indirect = 0.0
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(path)
    width, height = image.size
    pixels = np.empty(width * height * image.channels, np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(height, width, -1)[..., :3].astype(np.float64)


def write_png(path, linear, exposure=EXPOSURE):
    """(H, W, 3) linear radiance (row 0 at the bottom) -> an 8-bit sRGB PNG."""
    from hirad.core.lightmap import to_display_8bit

    height, width = linear.shape[:2]
    image = bpy.data.images.new("hirad_demo_png", width, height, alpha=False)
    image.pixels.foreach_set((to_display_8bit(linear, exposure) / 255.0).astype(np.float32)
                             .ravel())
    image.filepath_raw = path
    image.file_format = "PNG"
    image.save()
    bpy.data.images.remove(image)


def side_by_side(images, gap=4):
    """Images of one height, left to right, with white gaps."""
    height = images[0].shape[0]
    white = np.full((height, gap, 3), 1e3)
    parts = []
    for k, image in enumerate(images):
        parts += [image] + ([white] if k < len(images) - 1 else [])
    return np.concatenate(parts, axis=1)


def box_blur(image, size=5):
    """(H, W, 3) mean over size x size pixels (edges clamped)."""
    pad = size // 2
    padded = np.pad(image, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
    total = np.cumsum(np.cumsum(padded, axis=0), axis=1)
    total = np.pad(total, ((1, 0), (1, 0), (0, 0)))
    h, w = image.shape[:2]
    return (total[size:size + h, size:size + w] - total[:h, size:size + w]
            - total[size:size + h, :w] + total[:h, :w]) / size**2


def show_baked(context, use_lightmaps):
    """Every baked object emits its result: its lightmap (on the hirad_lightmap UV map), or
    the hirad_radiosity attribute (the add-on's preview material)."""
    if not use_lightmaps:
        from hirad.blender import preview

        return preview.enable(context)
    from hirad.blender import lightmaps

    count = 0
    for obj in context.scene.objects:
        image = lightmaps.find_lightmap_image(obj.name) if obj.type == "MESH" else None
        if image is None:
            continue
        material = bpy.data.materials.new(f"{obj.name} lightmap")
        if bpy.app.version < (5, 0, 0):  # 5.0: materials always use nodes
            material.use_nodes = True
        tree = material.node_tree
        tree.nodes.clear()
        uv = tree.nodes.new("ShaderNodeUVMap")
        uv.uv_map = lightmaps.LIGHTMAP_UV
        texture = tree.nodes.new("ShaderNodeTexImage")
        texture.image = image
        emission = tree.nodes.new("ShaderNodeEmission")
        output = tree.nodes.new("ShaderNodeOutputMaterial")
        tree.links.new(uv.outputs["UV"], texture.inputs["Vector"])
        tree.links.new(texture.outputs["Color"], emission.inputs["Color"])
        tree.links.new(emission.outputs[0], output.inputs["Surface"])
        if not obj.material_slots:
            obj.data.materials.append(None)
        for slot in obj.material_slots:
            slot.link = "OBJECT"
            slot.material = material
        count += 1
    return count


# --- the job -------------------------------------------------------------------------------


def relative_l2(values, reference, weight):
    return cycles_reference.relative_l2(values, reference, weight)


def versus_cycles(result, state_name="cornell_painted"):
    """The relative L2 (as text) of result's final-gathered reflected light B - E against the
    stored Cycles reference of the state, outside its edge band; '-' when the reference does
    not match this scene (make_validation.StaleReference: run tools/make-validation.sh)."""
    from hirad.core import validation

    state = make_validation.STATES[state_name]
    lights = make_validation.desired_lights(state, result)
    try:
        ref = make_validation.load_reference(state_name, result, lights)
    except (make_validation.StaleReference, OSError) as error:
        print(f"demo: no Cycles figure: {error}")
        return "-"
    values = make_validation.hirad_reflected(result, lights, ref["face_id"], ref["points"],
                                             gather=True)
    compared = validation.compare(values, ref["reference"].astype(np.float64), ref["weight"],
                                  ref["face_id"], ref["band"])
    return f"{compared.rel_l2:.2%}"


def run(args):
    enable_addon()
    from hirad.blender.session import SESSION

    sample = bpy.data.filepath
    os.makedirs(args.out, exist_ok=True)
    out = os.path.abspath(args.out)
    use_lightmaps = has_operator("hirad.bake_lightmaps")
    if not has_operator("hirad.update_lights"):
        raise SystemExit("demo_blender.py: this build of the add-on has no "
                         "hirad.update_lights: the painted lights cannot be applied")
    if not use_lightmaps:
        print("demo: hirad.bake_lightmaps is not registered: the pictures show the vertex "
              "colors hirad_radiosity instead of lightmaps", flush=True)
    rows, results, renders = [], {}, {}
    for method in METHODS:
        props = reopen(sample, args.resolution)
        props.lightmap_output_dir = os.path.join(out, f"lightmaps_{method.lower()}")
        props.lightmap_resolution = args.lightmap_resolution
        solve_seconds = timed(bpy.ops.hirad.solve)
        base = dict(SESSION.result.solver.stats())
        update_seconds = timed(bpy.ops.hirad.update_lights, method=method)
        result = SESSION.result
        stats = dict(result.solver.stats())
        bake_seconds = timed(bpy.ops.hirad.bake_lightmaps if use_lightmaps
                             else bpy.ops.hirad.bake_vertex_colors)
        results[method] = result
        if not rows:
            rows.append(("base solve", solve_seconds, base.get("seconds", solve_seconds),
                         base["elements"], base["links"], None, None))
        # Naive syncs the lights by FE and then re-solves: its solver time is the solve's.
        solver_seconds = stats["seconds"] if method == "NAIVE" else \
            stats.get("last_update_seconds", 0.0)
        rows.append((method.lower(), update_seconds, solver_seconds,
                     stats["elements"], stats["links"], result, bake_seconds))
        show_baked(bpy.context, use_lightmaps)
        renders[method] = render_linear(os.path.join(out, f"cornell_{method.lower()}.exr"),
                                        samples=args.baked_samples, bounces=0)
        write_png(os.path.join(out, f"cornell_{method.lower()}.png"), renders[method])
        print(f"demo: {method}: updated in {update_seconds:.3f} s, baked in "
              f"{bake_seconds:.3f} s, rendered", flush=True)

    # Errors against naive at the same points (bench_dynamic's "all" and "others").
    naive = results["NAIVE"]
    face_id, points, weight = cycles_reference.face_grid_points(naive.exported, n=16)
    lit_faces = {light["face"] for light in naive.solver.lights()}
    others = weight * ~np.isin(face_id, list(lit_faces))
    emission = naive.exported.emission[face_id]  # exact off the lit faces
    reference = naive.solver.radiosity_at(face_id, points, gather=False)
    reference_gathered = naive.solver.radiosity_at(face_id, points, gather=True)
    print()
    print(f"HiRad on {os.path.basename(sample)}: {naive.exported.num_faces} faces, painted "
          f"lights: {len(naive.solver.lights())} on {len(lit_faces)} face(s); errors over "
          f"{len(face_id)} points")
    header = (f"{'step':<11} {'seconds':>9} {'solver s':>9} {'elements':>9} {'links':>9} "
              f"{'+elements':>9} {'+links':>9} {'L2 all':>8} {'others':>8} {'reflect.':>8} "
              f"{'gathered':>8} {'Cycles':>8} {'speed-up':>8}")
    print(header)
    print("-" * len(header))
    base_elements, base_links = rows[0][3], rows[0][4]
    naive_seconds = rows[1][1]
    for step, seconds, solver_seconds, elements, links, result, _ in rows:
        if result is None:
            print(f"{step:<11} {seconds:>9.3f} {solver_seconds:>9.3f} {elements:>9,d} "
                  f"{links:>9,d}")
            continue
        values = result.solver.radiosity_at(face_id, points, gather=False)
        error_all = relative_l2(values, reference, weight)
        error_others = relative_l2(values, reference, others)
        error_reflected = relative_l2(values - emission, reference - emission, others)
        gathered = result.solver.radiosity_at(face_id, points, gather=True)
        error_gathered = relative_l2(gathered - emission, reference_gathered - emission, others)
        cycles_error = versus_cycles(result)
        print(f"{step:<11} {seconds:>9.3f} {solver_seconds:>9.3f} {elements:>9,d} "
              f"{links:>9,d} {elements - base_elements:>+9,d} {links - base_links:>+9,d} "
              f"{error_all:>8.3%} {error_others:>8.3%} {error_reflected:>8.3%} "
              f"{error_gathered:>8.3%} {cycles_error:>8} {naive_seconds / seconds:>7.1f}x")
    print("seconds: hirad.update_lights, wall clock; solver s: the solver's own time (AR, FE: "
          "stats()['last_update_seconds']; naive and base: the solve's); errors: relative L2 "
          "against naive of radiosity_at's reconstruction (gather=False) on all faces (L2 "
          "all), on the faces without a "
          "painted light (others), and of the reflected part B - E there (reflect.; gathered: "
          "both final-gathered at the points); Cycles: the final-gathered B - E against the "
          "stored Cycles reference (docs/validation.md); "
          "speed-up: naive's seconds / the row's")
    print()

    side = side_by_side([renders[m] for m in METHODS])
    write_png(os.path.join(out, "cornell_methods.png"), side)

    # Cycles path-traced, with the painted lights as Cycles emitters, against HiRad AR.
    reopen(sample, args.resolution)
    cycles_reference.add_painted_lights(bpy.context)
    cycles_reference.make_emission_one_sided(bpy.data.materials)
    start = time.perf_counter()
    cycles = render_linear(os.path.join(out, "cornell_cycles.exr"), samples=args.samples,
                           bounces=cycles_reference.REFERENCE_BOUNCES)
    cycles_seconds = time.perf_counter() - start
    write_png(os.path.join(out, "cornell_cycles.png"), cycles)
    hirad = renders["AR"]
    # The difference of local means (5 x 5 pixels): Cycles' noise at a few hundred samples
    # would hide everything else.
    difference = np.abs(box_blur(hirad) - box_blur(cycles))
    write_png(os.path.join(out, "cornell_cycles_vs_hirad.png"),
              side_by_side([cycles, hirad, 4.0 * difference]))
    image_error = relative_l2(box_blur(hirad).reshape(-1, 3), box_blur(cycles).reshape(-1, 3),
                              np.ones(hirad.shape[0] * hirad.shape[1]))
    print(f"Cycles ({args.samples} samples, {cycles.shape[1]} x {cycles.shape[0]} pixels, "
          f"{cycles_seconds:.1f} s) against HiRad AR: relative L2 of the 5 x 5 pixel means "
          f"{image_error:.2%} (pixels, light and AA included; the point bake of "
          f"tests/blender/test_validation.py measures the solver alone)")
    for name in ("cornell_naive.png", "cornell_ar.png", "cornell_fe.png", "cornell_methods.png",
                 "cornell_cycles.png", "cornell_cycles_vs_hirad.png"):
        print(f"demo: wrote {os.path.join(out, name)}")


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="demo_blender.py")
    parser.add_argument("--out", default="out")
    parser.add_argument("--samples", type=int, default=256,
                        help="Cycles samples of the path-traced reference picture")
    parser.add_argument("--baked-samples", type=int, default=16,
                        help="Cycles samples of the pictures of the baked result")
    parser.add_argument("--resolution", type=int, default=256, help="picture size (pixels)")
    # 128 texels a side: the final gather at 256 took 50 s an incremental method (200 s
    # naive, whose solution cuts the walls along the painted lights) on this 2-core machine.
    parser.add_argument("--lightmap-resolution", type=int, default=128,
                        help="texels per side of each object's lightmap")
    run(parser.parse_args(argv))


if __name__ == "__main__":
    main()
