"""HiRad from the command line: bake a .blend without opening the UI (issue 4, item 6).

    blender -b FILE.blend -P addon/cli.py -- --method ar --target lightmaps --out DIR
            [--save-blend] [--quality draft|medium|high] [--threads N] [--resolution N]
            [--png] [--no-lights]

Steps, each timed: enable the add-on (from this folder if it is not installed), `hirad.solve`
(the base lighting), `hirad.update_lights(method)` (the painted lights: vertex paint, masks,
stencils), then the bake: `hirad.bake_vertex_colors` (the `hirad_radiosity` attribute) or
`hirad.bake_lightmaps` (images saved as OpenEXR in DIR, PNG too with --png). DIR also gets
`<file>.ply` (the solved scene, per-vertex radiance), `hirad_stats.json` (what the table
prints) and, with --save-blend, `<file>.blend`.

Prints one line per step: seconds (wall clock), elements, links. Exits 0 on success and 1 on
any failure, with the error on stderr ("hirad cli: error: ..."); bad arguments exit 2
(argparse). A missing operator (a build of the add-on without update_lights) is a warning for
update_lights and an error for the bake that was asked for.

This file is a script, not part of the add-on's package: Blender runs it as `__main__`, and
`make_samples.py` / `tools/demo_blender.py` import `ensure_addon` from it.
"""

import argparse
import atexit
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ADDON = "hirad"
METHODS = ("naive", "ar", "fe")
TARGETS = ("lightmaps", "vertex_colors")
QUALITIES = ("draft", "medium", "high")


class CliError(RuntimeError):
    """A failure the command line reports (message for the user) and exits 1 on."""


def addon_package():
    """The enabled add-on's package: `hirad` (a legacy add-on) or e.g.
    `bl_ext.user_default.hirad` (a Blender 4.2+ extension), found from its solve operator."""
    module = bpy.types.HIRAD_OT_solve.__module__  # "<package>.blender.operators"
    return importlib.import_module(module.rsplit(".blender.", 1)[0])


def ensure_addon():
    """Enables the add-on `hirad` and returns its package.

    Enabled already (e.g. as a 4.2+ extension): that package. Installed (a scripts folder
    holds addons/hirad): enabled as is. Otherwise this folder, which holds the add-on's
    __init__.py, becomes importable as `hirad` through a symlink in a temporary folder put on
    sys.path (removed at exit).
    """
    if hasattr(bpy.types, "HIRAD_OT_solve"):
        return addon_package()
    import addon_utils

    if importlib.util.find_spec(ADDON) is None:
        if not os.path.exists(os.path.join(HERE, "__init__.py")):
            raise CliError(f"the add-on '{ADDON}' is not installed and {HERE} is not its folder")
        folder = tempfile.mkdtemp(prefix="hirad-cli-")
        atexit.register(shutil.rmtree, folder, True)
        os.symlink(HERE, os.path.join(folder, ADDON))
        sys.path.insert(0, folder)
    module = addon_utils.enable(ADDON, default_set=False)
    if module is None or not hasattr(bpy.types, "HIRAD_OT_solve"):
        raise CliError(f"the add-on '{ADDON}' did not enable (see the messages above)")
    return addon_package()


def operator_available(idname):
    """Whether operator `idname` ('hirad.update_lights') is registered."""
    module, name = idname.split(".")
    return hasattr(bpy.types, f"{module.upper()}_OT_{name}")


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="blender -b FILE.blend -P cli.py --",
        description="Solve a .blend with HiRad, apply its painted lights and bake.")
    parser.add_argument("--method", type=str.lower, choices=METHODS, default="ar",
                        help="how the painted lights are applied (default: ar)")
    parser.add_argument("--target", choices=TARGETS, default="vertex_colors",
                        help="bake into the hirad_radiosity attribute or into lightmaps")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--save-blend", action="store_true",
                        help="save the baked file as DIR/<name>.blend")
    parser.add_argument("--quality", type=str.lower, choices=QUALITIES,
                        help="solver preset (default: the file's scene.hirad settings)")
    parser.add_argument("--threads", type=int, help="worker threads (0: all cores)")
    parser.add_argument("--resolution", type=int, help="lightmap texels per side")
    parser.add_argument("--png", action="store_true", help="lightmaps: also save 8-bit PNGs")
    parser.add_argument("--no-lights", action="store_true",
                        help="skip update_lights: bake the base solution only")
    return parser.parse_args(argv)


def run_operator(idname, **kwargs):
    """Runs bpy.ops.<idname>(**kwargs); CliError with the operator's reports on failure.

    An operator that reports an ERROR makes bpy.ops raise RuntimeError("Error: ...") in the
    background; one that returns CANCELLED without an error is a failure too.
    """
    group, name = idname.split(".")
    operator = getattr(getattr(bpy.ops, group), name)
    try:
        result = operator(**kwargs)
    except RuntimeError as error:
        message = str(error).strip().replace("Error: ", "", 1)
        raise CliError(f"{idname} failed: {message}") from None
    if "FINISHED" not in result:
        raise CliError(f"{idname} did not finish ({', '.join(sorted(result))})")


def solver_numbers(session):
    """(elements, links) of the current solution."""
    stats = dict(session.result.solver.stats())
    return int(stats["elements"]), int(stats["links"])


class StepTable:
    """The printed table: one row per step, in seconds (wall clock), elements, links."""

    def __init__(self):
        self.rows = []

    def add(self, step, seconds, elements=None, links=None, **extra):
        row = {"step": step, "seconds": round(seconds, 6), "elements": elements,
               "links": links, **extra}
        self.rows.append(row)
        numbers = (f"{elements:>10,d} {links:>12,d}" if elements is not None
                   else f"{'':>10} {'':>12}")
        print(f"hirad cli: {step:<24} {seconds:>9.3f} s {numbers}", flush=True)
        return row


def apply_settings(scene, args):
    """--quality, --threads, lightmap options -> scene.hirad. The solve is the base lighting
    alone (`paint_on_solve` off), so that update_lights applies the painted lights by the
    method asked for and is timed on its own."""
    props = scene.hirad
    if hasattr(props, "paint_on_solve"):
        props.paint_on_solve = False
    if args.quality:
        props.quality = args.quality.upper()
    if args.threads is not None:
        props.threads = args.threads
    if args.resolution is not None:
        props.lightmap_resolution = args.resolution
    if args.target == "lightmaps":
        props.lightmap_output_dir = args.out
        props.lightmap_save_png = bool(props.lightmap_save_png or args.png)


def write_ply(package, result, path):
    """The solved scene as a PLY of per-vertex radiance (`_hirad.write_ply`)."""
    scene_data = importlib.import_module(f"{package.__name__}.core.scene_data")
    hirad = scene_data.native_module()
    hirad.write_ply(path, scene_data.make_native_scene(result.exported, hirad), result.solver)


def run(args):
    """The whole job; returns the stats dict written to hirad_stats.json."""
    start = time.perf_counter()
    package = ensure_addon()
    session = importlib.import_module(f"{package.__name__}.blender.session").SESSION

    os.makedirs(args.out, exist_ok=True)
    args.out = os.path.abspath(args.out)
    scene = bpy.context.scene
    apply_settings(scene, args)
    blend = bpy.data.filepath
    name = os.path.splitext(os.path.basename(blend))[0] if blend else "untitled"
    table = StepTable()
    print(f"hirad cli: {name}: method {args.method}, target {args.target}, quality "
          f"{scene.hirad.quality.lower()}", flush=True)
    print(f"hirad cli: {'step':<24} {'seconds':>11} {'elements':>10} {'links':>12}")
    table.add("enable add-on", time.perf_counter() - start)

    t = time.perf_counter()
    run_operator("hirad.solve")
    elements, links = solver_numbers(session)
    table.add("solve", time.perf_counter() - t, elements, links,
              faces=int(session.result.exported.num_faces))

    lights_applied = False
    if args.no_lights:
        pass
    elif operator_available("hirad.update_lights"):
        t = time.perf_counter()
        run_operator("hirad.update_lights", method=args.method.upper())
        elements, links = solver_numbers(session)
        lights = len(session.result.solver.lights())
        table.add(f"update_lights ({args.method})", time.perf_counter() - t, elements, links,
                  lights=lights)
        lights_applied = True
    else:
        print("hirad cli: warning: this build of the add-on has no hirad.update_lights: the "
              "painted lights are not applied; baking the base solution", file=sys.stderr,
              flush=True)

    t = time.perf_counter()
    if args.target == "vertex_colors":
        run_operator("hirad.bake_vertex_colors")
    elif operator_available("hirad.bake_lightmaps"):
        run_operator("hirad.bake_lightmaps")
    else:
        raise CliError("this build of the add-on has no hirad.bake_lightmaps: use "
                       "--target vertex_colors")
    table.add(f"bake {args.target}", time.perf_counter() - t)

    t = time.perf_counter()
    outputs = [os.path.join(args.out, f"{name}.ply")]
    write_ply(package, session.result, outputs[0])
    if args.target == "lightmaps":
        outputs += sorted(os.path.join(args.out, f) for f in os.listdir(args.out)
                          if f.lower().endswith((".exr", ".png")))
    if args.save_blend:
        outputs.append(os.path.join(args.out, f"{name}.blend"))
        bpy.ops.wm.save_as_mainfile(filepath=outputs[-1], copy=True, compress=True)
    table.add("save", time.perf_counter() - t)
    total = time.perf_counter() - start
    print(f"hirad cli: {'total':<24} {total:>9.3f} s", flush=True)
    stats = {"file": blend, "method": args.method, "target": args.target,
             "quality": scene.hirad.quality.lower(), "lights_applied": lights_applied,
             "steps": table.rows, "seconds": round(total, 6),
             "solver": {k: v for k, v in dict(session.result.solver.stats()).items()
                        if isinstance(v, (int, float, str, bool))},
             "outputs": outputs}
    with open(os.path.join(args.out, "hirad_stats.json"), "w") as f:
        json.dump(stats, f, indent=1)
    for path in outputs:
        print(f"hirad cli: wrote {path}")
    return stats


def main(argv=None):
    argv = sys.argv[sys.argv.index("--") + 1:] if argv is None and "--" in sys.argv else argv
    args = parse_args(argv or [])
    try:
        run(args)
    except CliError as error:
        print(f"hirad cli: error: {error}", file=sys.stderr, flush=True)
        return 1
    except Exception as error:  # a bug: still a clear message and a non-zero exit
        import traceback

        traceback.print_exc()
        print(f"hirad cli: error: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
