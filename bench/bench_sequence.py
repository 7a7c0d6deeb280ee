"""bench_sequence: a day of sun through window_room's window, baked as lightmap sequences.

    BLENDER_USER_SCRIPTS=DIR blender -b --factory-startup blend_samples/window_room.blend \
        -P bench/bench_sequence.py -- [--frames 240] [--resolution 256] [--naive-every 24]
        [--out DIR] [--methods AR,FE]

(DIR/addons/hirad a symlink to addon/, as tools/blender-tests.sh makes it; without one the
add-on is enabled from this tree, as addon/cli.py does.) window_room's Sun lamp is keyframed
over an afternoon by make_samples.py (frames 1-240: azimuth 250 -> 295 degrees, elevation
35 -> 6 degrees: the patch of sun crosses the floor and climbs the east wall); a Sun lamp of
another file without animation gets a day path here (azimuth 200 -> 300, elevation 50 -> 8, a
key every 12 frames). Then, in this one process:

- for each method (AR, FE): `hirad.bake_sequence` of frames 1..N, LIGHTMAPS at the given
  resolution: one full solve, N - 1 incremental updates, N x objects EXR files;
- NAIVE (the reference, a full solve per frame) on every k-th frame (`--naive-every`), which
  also gives the error of AR and FE at those frames: the area-weighted relative L2 of the face
  radiosities (the dynamic-light tests' measure), and the relative L2 over all lightmap texels
  of the frame's files (emission included), against the naive ones.

Per-frame seconds are wall clock from core.sequence.FrameRecord: read (frame_set, export hash,
painted lights, sun raster), update (the solver's update; the first frame is a full solve) and
write (sampling, dilation, EXR through save_render). Prints a table; asserts nothing.
"""

import argparse
import math
import os
import shutil
import sys
import tempfile
import time

import bpy
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "addon"))
from cli import ensure_addon  # noqa: E402  (enables the add-on from this tree if needed)

DAY_AZIMUTH = (200.0, 300.0)  # degrees clockwise from +y (north)
DAY_ELEVATION = (50.0, 8.0)  # degrees above the horizon
KEY_EVERY = 12  # frames between the Sun lamp's keyframes


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="bench_sequence.py")
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--naive-every", type=int, default=24)
    parser.add_argument("--methods", default="AR,FE")
    parser.add_argument("--out", default="")
    return parser.parse_args(argv)


def sun_direction(azimuth, elevation):
    a, e = math.radians(azimuth), math.radians(elevation)
    return (math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e))


def animate_suns(scene, frames):
    """Keyframes every unanimated Sun lamp's rotation along the day path (Eulers kept
    continuous between keys); returns the Sun lamps' names."""
    from mathutils import Vector

    names = []
    for obj in scene.objects:
        if obj.type != "LIGHT" or obj.data.type != "SUN":
            continue
        names.append(obj.name)
        if obj.animation_data is not None and obj.animation_data.action is not None:
            continue
        obj.rotation_mode = "XYZ"
        keys = sorted(set(list(range(1, frames + 1, KEY_EVERY)) + [frames]))
        previous = None
        for frame in keys:
            t = (frame - 1) / max(frames - 1, 1)
            azimuth = DAY_AZIMUTH[0] + t * (DAY_AZIMUTH[1] - DAY_AZIMUTH[0])
            elevation = DAY_ELEVATION[0] + t * (DAY_ELEVATION[1] - DAY_ELEVATION[0])
            quat = Vector(sun_direction(azimuth, elevation)).to_track_quat("Z", "Y")
            euler = quat.to_euler("XYZ") if previous is None else quat.to_euler("XYZ", previous)
            obj.rotation_euler = previous = euler
            obj.keyframe_insert("rotation_euler", frame=frame)
    return names


def exr_rgb(path):
    image = bpy.data.images.load(path, check_existing=False)
    try:
        pixels = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(-1, 4)[:, :3].copy()
    finally:
        bpy.data.images.remove(image)


def frame_files(directory, frame):
    from hirad.core import sequence as core_sequence

    return sorted(os.path.join(directory, d, core_sequence.frame_name(frame, "exr"))
                  for d in os.listdir(directory)
                  if os.path.isdir(os.path.join(directory, d)))


def texel_error(directory, reference, frame):
    """Relative L2 over all texels of a frame's files against the reference's."""
    num = den = 0.0
    for a, b in zip(frame_files(directory, frame), frame_files(reference, frame)):
        got, want = exr_rgb(a), exr_rgb(b)
        num += float(np.sum((got - want) ** 2))
        den += float(np.sum(want ** 2))
    return math.sqrt(num / den) if den > 0 else float("nan")


def bake(method, frames, step, directory, keep=()):
    """Runs hirad.bake_sequence; also returns {frame: ((F, 3) face radiosity, (F,) face
    areas)} of the frames in `keep`, read from the solver after each frame."""
    from hirad.blender import ops_sequence
    from hirad.core import scene_data

    faces = {}

    def hook(record, solver, exported):
        if record.frame in keep:
            areas = scene_data.face_areas(exported.vertices, exported.face_sizes,
                                          exported.face_indices)
            faces[record.frame] = (solver.face_radiosity().copy(), areas)

    ops_sequence.FRAME_HOOKS.append(hook)
    t = time.perf_counter()
    try:
        result = bpy.ops.hirad.bake_sequence(frame_start=1, frame_end=frames, frame_step=step,
                                             method=method, target="LIGHTMAPS",
                                             directory=directory)
    finally:
        ops_sequence.FRAME_HOOKS.remove(hook)
    seconds = time.perf_counter() - t
    if result != {"FINISHED"}:
        raise SystemExit(f"bench_sequence: bake_sequence {method} did not finish")
    last = ops_sequence.LAST_SEQUENCE
    return (seconds, list(last["records"]), list(last["warnings"]), dict(last["write_seconds"]),
            faces)


def face_error(got, want):
    """Area-weighted relative L2 of face radiosities (tests/python/test_dynamic.py's)."""
    (a, areas), (b, _) = got, want
    return math.sqrt(float(np.sum(areas[:, None] * (a - b) ** 2))
                     / float(np.sum(areas[:, None] * b ** 2)))


def main():
    args = parse_args()
    ensure_addon()
    scene = bpy.context.scene
    suns = animate_suns(scene, args.frames)
    scene.frame_start, scene.frame_end = 1, args.frames
    scene.hirad.lightmap_resolution = args.resolution
    out = args.out or tempfile.mkdtemp(prefix="hirad-bench-seq-")
    from hirad.blender import paint_read, session
    from hirad.core import sequence as core_sequence

    print(f"bench_sequence: {os.path.basename(bpy.data.filepath) or 'untitled'}, "
          f"{args.frames} frames, {args.resolution}² lightmaps, quality "
          f"{scene.hirad.quality.lower()}, Sun lamps animated: {', '.join(suns) or 'none'}; "
          f"files in {out}")
    rows, runs = [], {}
    sample_frames = list(range(1, args.frames + 1, args.naive_every))
    for method in [m.strip().upper() for m in args.methods.split(",") if m.strip()]:
        directory = os.path.join(out, method.lower())
        seconds, records, warnings, parts, faces = bake(method, args.frames, 1, directory,
                                                        sample_frames)
        runs[method] = directory
        rows.append((method, seconds, records, warnings, parts, faces))
    naive_dir = os.path.join(out, "naive")
    seconds, naive_records, _, naive_parts, naive_faces = bake(
        "NAIVE", args.frames, args.naive_every, naive_dir, sample_frames)

    kinds = {}
    scene.frame_set(sample_frames[len(sample_frames) // 2])
    exported = session.SESSION.result.exported if session.SESSION.result else None
    if exported is None:
        from hirad.blender import export

        exported = export.export_scene(bpy.context, area_lights_as_lights=True)
    for light in paint_read.paint_lights(paint_read.read_paint(bpy.context, exported),
                                         exported):
        kinds[light.source or light.kind] = kinds.get(light.source or light.kind, 0) + 1
    print(f"bench_sequence: lights at frame {scene.frame_current}: "
          + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())))

    print()
    print(f"{'method':<7} {'frames':>6} {'total s':>8} {'solve s':>8} {'update ms':>10} "
          f"{'median':>7} {'max':>7} {'read ms':>8} {'write ms':>9} {'files':>6}   "
          f"error vs naive, mean / max over the naive frames: faces; texels")
    for method, total, records, warnings, _parts, faces in rows:
        updates = [1e3 * r.update_seconds for r in records if not r.resolved]
        solves = sum(r.update_seconds for r in records if r.resolved)
        texels = [texel_error(runs[method], naive_dir, f) for f in sample_frames]
        face = [face_error(faces[f], naive_faces[f]) for f in sample_frames]
        print(f"{method:<7} {len(records):>6} {total:>8.2f} {solves:>8.2f} "
              f"{np.mean(updates):>10.2f} {np.median(updates):>7.2f} {np.max(updates):>7.2f} "
              f"{1e3 * np.mean([r.read_seconds for r in records]):>8.2f} "
              f"{1e3 * np.mean([r.write_seconds for r in records]):>9.2f} "
              f"{sum(len(r.files) for r in records):>6}   "
              f"{100 * np.mean(face):.2f}% / {100 * np.max(face):.2f}%; "
              f"{100 * np.mean(texels):.2f}% / {100 * np.max(texels):.2f}%")
        print(f"    mesh: {records[0].elements:,} elements / {records[0].links:,} links after "
              f"frame {records[0].frame}, {records[-1].elements:,} / {records[-1].links:,} "
              f"after frame {records[-1].frame}")
        for message in warnings[:3]:
            print(f"    warning: {message}")
    solve_ms = [1e3 * r.update_seconds for r in naive_records]
    print(f"{'NAIVE':<7} {len(naive_records):>6} {seconds:>8.2f} {sum(solve_ms) / 1e3:>8.2f} "
          f"{np.mean(solve_ms):>10.2f} {np.median(solve_ms):>7.2f} {np.max(solve_ms):>7.2f} "
          f"{1e3 * np.mean([r.read_seconds for r in naive_records]):>8.2f} "
          f"{1e3 * np.mean([r.write_seconds for r in naive_records]):>9.2f} "
          f"{sum(len(r.files) for r in naive_records):>6}   (every {args.naive_every}th frame: "
          f"a full solve each)")
    print(f"\nwriting, ms per frame: {'sample':>8} {'margins':>8} {'EXR save':>9}")
    for method, _total, records, _warnings, parts, _faces in \
            rows + [("NAIVE", 0, naive_records, [], naive_parts, {})]:
        n = max(sum(r.written for r in records), 1)
        print(f"  {method:<22} {1e3 * parts['sample'] / n:>8.1f} "
              f"{1e3 * parts['margins'] / n:>8.1f} {1e3 * parts['save'] / n:>9.1f}")
    if rows:
        mean_update = np.mean([r.update_seconds for r in rows[0][2] if not r.resolved])
        print(f"\nnaive per frame / {rows[0][0]} update: "
              f"{np.mean(solve_ms) / 1e3 / mean_update:.0f}x; a naive {args.frames}-frame "
              f"sequence would take about {np.mean(solve_ms) / 1e3 * args.frames:.0f} s of "
              f"solving")
    if not args.out:
        shutil.rmtree(out, ignore_errors=True)
    del core_sequence


if __name__ == "__main__":
    main()
