"""bench_live: paint change to new lightmap-preview pixels, the live mode's latency.

    BLENDER_USER_SCRIPTS=DIR blender -b --factory-startup blend_samples/cornell_box.blend \
        -P bench/bench_live.py -- [--changes 20] [--methods FE,AR] [--density 0]
    BLENDER_USER_SCRIPTS=DIR blender -b --factory-startup blend_samples/window_room.blend \
        -P bench/bench_live.py -- --sun [--changes 20] [--step 12]

(DIR/addons/hirad a symlink to addon/, as tools/blender-tests.sh makes it; without one the
add-on is enabled from this tree.) The scene is solved at its own settings with its painted
lights, the lightmap preview turned on (`scene.hirad.preview_texel_density`, 0: automatic),
the live mode started; then, per method (a new solve each):

- paint (default): `--changes` edits of the mask of the first object that has one (the Cornell
  back wall's): a bright square of 1/8 of the mask's side, moved along the mask's top rows a
  step each time (one mask light removed and added: a new light each change);
- `--sun`: frame changes of `--step` frames (window_room's Sun lamp moves through its
  afternoon: its sun patches are new lights each frame).

Each change is one `hirad.live_step`, timed by the live mode itself (ops_lights.LIVE.latency:
read the paint, diff the lights, the solver's update, the preview's refresh from prepared
samples, the upload of changed images). Then a quiet step settles the preview (its texels
gathered again: what `hirad.bake_lightmaps` gives); "before settling" is the relative L2 over
all preview texels of the last live values against the settled ones. Prints a table; asserts
nothing.
"""

import argparse
import os
import sys
import time

import bpy
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "addon"))
from cli import ensure_addon  # noqa: E402  (enables the add-on from this tree if needed)

PHASES = ("read", "diff", "update", "refresh", "upload")


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="bench_live.py")
    parser.add_argument("--changes", type=int, default=20)
    parser.add_argument("--methods", default="FE,AR")
    parser.add_argument("--density", type=float, default=0.0)
    parser.add_argument("--sun", action="store_true", help="frame changes instead of paint")
    parser.add_argument("--step", type=int, default=12, help="frames per change with --sun")
    return parser.parse_args(argv)


def preview_pixels(lightmap_preview, lightmaps):
    return np.concatenate([np.array(lightmaps.find_lightmap_image(item.name).pixels[:],
                                    np.float64) for item in lightmap_preview.kept().objects])


def paint_changes(count):
    """Callables that each move a bright square along the top of the first mask."""
    obj = next(o for o in bpy.data.objects if o.type == "MESH" and o.hirad.emit_mask)
    mask = obj.hirad.emit_mask
    width, height = mask.size
    original = np.array(mask.pixels[:], np.float32).reshape(height, width, 4)
    side = max(width // 8, 1)
    row0 = height - side - height // 32

    def change(k):
        rgba = original.copy()
        col0 = (k * width // (2 * count)) % max(width - side, 1)
        rgba[row0:row0 + side, col0:col0 + side, :3] = 1.0
        mask.pixels.foreach_set(rgba.ravel())
        mask.update()
    return [lambda k=k: change(k) for k in range(count)], f"{obj.name}'s mask {width}x{height}"


def sun_changes(count, step):
    scene = bpy.context.scene
    start = scene.frame_start
    return [lambda f=start + step * (k + 1): scene.frame_set(f) for k in range(count)], \
        f"frames {start + step}..{start + step * count} step {step}"


def run_method(method, args):
    from hirad.blender import lightmap_preview, lightmaps, ops_lights

    scene = bpy.context.scene
    props = scene.hirad
    scene.frame_set(scene.frame_start)
    if props.preview_active:
        bpy.ops.hirad.preview()
    props.preview_target = "LIGHTMAPS"
    props.preview_texel_density = args.density
    props.live_method = method
    lightmap_preview.clear()
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    t0 = time.perf_counter()
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    preview_seconds = time.perf_counter() - t0
    state = lightmap_preview.kept()
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    changes, what = (sun_changes(args.changes, args.step) if args.sun
                     else paint_changes(args.changes))
    rows, walls = [], []
    for change in changes:
        change()
        t = time.perf_counter()
        bpy.ops.hirad.live_step()
        walls.append(time.perf_counter() - t)
        if ops_lights.LIVE.state == "UPDATED":
            rows.append([getattr(ops_lights.LIVE.latency, p) for p in PHASES])
    live = preview_pixels(lightmap_preview, lightmaps)
    t = time.perf_counter()
    bpy.ops.hirad.live_step()  # no change: settles
    settle_seconds = time.perf_counter() - t
    settled = preview_pixels(lightmap_preview, lightmaps)
    error = float(np.linalg.norm(live - settled) / np.linalg.norm(settled))
    ops_lights._stop_live("")
    return dict(method=method, what=what, texels=state.texels, objects=len(state.objects),
                density=state.density, preview=preview_seconds, rows=np.array(rows) * 1e3,
                walls=np.array(walls) * 1e3, settle=settle_seconds, error=error)


def main():
    args = parse_args()
    ensure_addon()
    results = [run_method(m.strip().upper(), args) for m in args.methods.split(",") if m.strip()]
    first = results[0]
    print(f"\nbench_live: {os.path.basename(bpy.data.filepath)}, {first['what']}; preview "
          f"{first['texels']:,} texels on {first['objects']} objects ({first['density']:.1f} "
          f"per unit), Blender {bpy.app.version_string}")
    print(f"| method | changes | {' | '.join(PHASES)} | total ms (mean) | max | live_step wall "
          f"| preview on s | settle s | before settling |")
    print("|---" * (len(PHASES) + 8) + "|")
    for r in results:
        rows = r["rows"]
        if len(rows) == 0:
            print(f"| {r['method']} | 0 | no update |")
            continue
        means = rows.mean(axis=0)
        total = rows.sum(axis=1)
        print(f"| {r['method']} | {len(rows)} | " + " | ".join(f"{m:.1f}" for m in means)
              + f" | {total.mean():.1f} | {total.max():.1f} | {r['walls'].mean():.1f} | "
              f"{r['preview']:.2f} | {r['settle']:.2f} | {100 * r['error']:.2f}% |")


main()
