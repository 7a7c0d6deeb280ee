"""Stored Cycles references for the validation states (docs/validation.md). Runs in Blender:

    blender -b --factory-startup --python-exit-code 1 -P tools/make_validation.py -- \
        [NAMES...] [--samples N] [--points N] [--out DIR]

(with the add-on installed, as tools/blender-tests.sh installs it; `bash
tools/make-validation.sh ARGS` does both). For each state (all of STATES by default) it opens
the sample, solves it once through the add-on (for the exported faces and the painted lights),
lays a probe grid over every face (tools/cycles_reference.py, ProbeGrid; about --points
interior points over the whole scene, spaced evenly), and bakes with Cycles the reflected
radiance B - E at the probe points twice, N / 2 samples each with seeds 0 and 1, so that their
difference gives the reference's noise. It writes tests/data/validation/<name>.npz (see
`save_reference` for the fields).

tests/blender/test_validation.py imports this file for the states (`open_state`,
`solve_state`) and for what it checks against a stored file (`load_reference`).
"""

import argparse
import dataclasses
import datetime
import os
import sys
import time

import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

import cycles_reference  # noqa: E402  (tools/, this folder)

SAMPLES_DIR = os.path.join(ROOT, "blend_samples")
DATA_DIR = os.path.join(ROOT, "tests", "data", "validation")
DEFAULT_SAMPLES = 8192
DEFAULT_POINTS = 6000
SEEDS = (0, 1)
FORMAT = 1  # bump when the fields of the stored file change


@dataclasses.dataclass(frozen=True)
class State:
    """One validation state: a sample scene, lit by its base lighting only or with its painted
    lights (and suns) too, at a frame."""

    name: str
    blend: str
    painted: bool
    frame: int = 1
    description: str = ""


STATES = {s.name: s for s in (
    State("cornell", "cornell_box.blend", False, description="the Cornell box, its ceiling "
          "light only"),
    State("cornell_painted", "cornell_box.blend", True, description="the Cornell box with the "
          "painted window stencil and blob mask on the back wall"),
    State("office", "office.blend", True, description="the office: ceiling panel and the two "
          "monitors' painted screens"),
    State("window_room", "window_room.blend", True, frame=1, description="the window room at "
          "frame 1: sky pane, sun through the window, painted sun patch"),
)}


def enable_addon():
    import addon_utils

    if not hasattr(bpy.types, "HIRAD_OT_solve"):
        if addon_utils.enable("hirad", default_set=False) is None:
            raise SystemExit("make_validation.py: the add-on 'hirad' is not installed (set "
                             "BLENDER_USER_SCRIPTS to a folder with addons/hirad)")


def open_state(state):
    """Opens the state's sample at its frame, its HiRad preview off (the user's materials back
    on its slots), painted lights off at solve time (they are applied by solve_state's update,
    or not at all for a base state). scene.hirad."""
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES_DIR, state.blend))
    scene = bpy.context.scene
    scene.frame_set(state.frame)
    props = scene.hirad
    if props.preview_active:  # the samples open with it: Cycles must see the user's materials
        bpy.ops.hirad.preview()
    props.paint_on_solve = False
    return props


def solve_state(state, method="NAIVE"):
    """Solves the open state at the sample's own settings through the add-on: hirad.solve,
    then for a painted state hirad.update_lights(method=method). The SolveResult."""
    from hirad.blender.session import SESSION

    if bpy.ops.hirad.solve() != {"FINISHED"}:
        raise RuntimeError(f"{state.name}: hirad.solve failed")
    if state.painted and bpy.ops.hirad.update_lights(method=method) != {"FINISHED"}:
        raise RuntimeError(f"{state.name}: hirad.update_lights({method}) failed")
    return SESSION.result


def desired_lights(state, result):
    """The painted lights (and suns) of the open scene on `result`'s faces, as the add-on
    reads them (core.lights.DesiredLight list); none for a base state."""
    from hirad.blender import paint_read

    if not state.painted:
        return []
    inputs = paint_read.read_paint(bpy.context, result.exported)
    return paint_read.paint_lights(inputs, result.exported)


def hirad_reflected(result, lights, face_id, points, gather):
    """(P, 3) HiRad's reflected radiance B - E at points on faces face_id: radiosity_at (the
    final gather with `gather`, else the reconstruction) less the faces' emission and the
    painted lights' emission at each point (the direct sun stays: it is reflected light)."""
    from hirad.core import validation

    radiance = result.solver.radiosity_at(face_id, points, gather=gather)
    return (radiance - result.exported.emission[face_id]
            - validation.light_emission_at(lights, result.exported, face_id, points))


# --- the reference ------------------------------------------------------------------------


def face_signature(exported):
    """Per exported face: centroid (F, 3), area (F,), reflectance and emission (F, 3), all
    float64, for telling whether a scene is still the one a reference was made on."""
    from hirad.core import scene_data

    offsets = exported.corner_offsets
    centroid = np.add.reduceat(exported.vertices[exported.face_indices], offsets[:-1], axis=0) \
        / exported.face_sizes[:, None]
    area = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    return centroid, area, exported.reflectance, exported.emission


def make_reference(state, samples, points):
    """Bakes one state's reference; a dict of the stored file's fields."""
    from hirad.core import validation

    props = open_state(state)
    del props
    result = solve_state(state, "NAIVE")
    lights = desired_lights(state, result)
    made = []
    if state.painted:
        made, _ = cycles_reference.add_painted_lights(bpy.context)
    cycles_reference.make_emission_one_sided(bpy.data.materials)
    openings = [o for o in bpy.context.scene.objects if o.type == "MESH" and o.hirad.is_opening]
    exported = result.exported
    from hirad.core import scene_data

    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    spacing = float(np.sqrt(areas.sum() / points))
    probe = cycles_reference.ProbeGrid(result, n=cycles_reference.grid_cuts(exported, spacing),
                                       uv_map="UVMap", keep=made + openings, color="hirad_emit")
    print(f"{state.name}: {int(probe.interior.sum())} probe points ({len(probe.points)} baked "
          f"vertices), spacing {spacing * 100:.1f} cm", flush=True)
    bakes, seconds = [], 0.0
    for seed in SEEDS:
        start = time.perf_counter()
        bakes.append(probe.bake_cycles(samples // len(SEEDS), seed))
        seconds += time.perf_counter() - start
        print(f"{state.name}: bake seed {seed}, {samples // len(SEEDS)} samples: "
              f"{time.perf_counter() - start:.0f} s", flush=True)
    keep = probe.interior
    face_id = probe.face_id[keep]
    # The points as stored (float32): a point on a mask texel's edge must take the same texel
    # when the test evaluates the emission there again.
    at = probe.points[keep].astype(np.float32).astype(np.float64)
    band = validation.edge_band(exported, lights, face_id, at)
    weight = probe.weight[keep]
    reference = 0.5 * (bakes[0] + bakes[1])[keep]
    difference = (bakes[0] - bakes[1])[keep]
    noise = validation.relative_l2(bakes[0][keep], bakes[1][keep], weight * ~band) / 2
    names = [s.name for s in exported.sources]
    centroid, area, reflectance, emission = face_signature(exported)
    probe.remove()
    fields = dict(
        format=np.int32(FORMAT), state=state.name, description=state.description,
        blend=state.blend, frame=np.int32(state.frame), painted=np.bool_(state.painted),
        blender=bpy.app.version_string, samples=np.int32(samples), seeds=np.int32(SEEDS),
        date=datetime.date.today().isoformat(), cycles_seconds=np.float32(seconds),
        noise=np.float32(noise), content_hash=result.content_hash,
        points=at.astype(np.float32), face_id=face_id.astype(np.int32),
        object_index=exported.face_chunk[face_id].astype(np.int16),
        polygon=exported.face_polygon[face_id].astype(np.int32),
        objects=np.array(names), weight=weight.astype(np.float32), band=band,
        reference=reference.astype(np.float32), half_difference=difference.astype(np.float32),
        emission=(exported.emission[face_id] + validation.light_emission_at(
            lights, exported, face_id, at)).astype(np.float32),
        sun=validation.light_emission_at(lights, exported, face_id, at, sun=True)
        .astype(np.float32),
        face_centroid=centroid.astype(np.float32), face_area=area.astype(np.float32),
        face_reflectance=reflectance.astype(np.float32),
        face_emission=emission.astype(np.float32))
    print(f"{state.name}: Cycles {seconds:.0f} s for {samples} samples, noise of the mean "
          f"{noise:.2%} ({int(band.sum())} of {len(band)} points in the edge band)", flush=True)
    return fields


def reference_path(name, directory=DATA_DIR):
    return os.path.join(directory, f"{name}.npz")


def save_reference(fields, directory=DATA_DIR):
    """Writes tests/data/validation/<state>.npz (numpy's compressed npz). Per probe point
    (P of them): points (P, 3) world m, face_id (P,) solver face, object_index (P,) into
    objects (the export's sources) and polygon (P,) the polygon of that object's evaluated
    mesh, weight (P,) m^2 of surface the point stands for, band (P,) within 3 cm of an
    emitter's edge or the direct sun's (validation.edge_band), reference (P, 3) Cycles' B - E (W sr^-1 m^-2; the mean of the two bakes),
    half_difference (P, 3) bake seed 0 - bake seed 1, emission (P, 3) HiRad's E there (the
    faces' and the painted lights'), sun (P, 3) HiRad's direct sun there. Per exported face
    (F): face_centroid, face_area, face_reflectance, face_emission. And: state, description,
    blend, frame, painted, blender (version), samples (both bakes), seeds, date,
    cycles_seconds, noise (rel. L2 noise of the reference outside the band), content_hash
    (ExportedScene.content_hash), format."""
    os.makedirs(directory, exist_ok=True)
    path = reference_path(str(fields["state"]), directory)
    np.savez_compressed(path, **fields)
    return path


class StaleReference(AssertionError):
    """The scene no longer is the one the stored reference was made on."""


def load_reference(name, result, lights, directory=DATA_DIR):
    """The stored reference of state `name` (a dict of arrays) checked against the open
    scene's solution `result` and its painted lights `lights`. Raises StaleReference, saying
    what differs, when the scene changed: its exported faces (count, places, areas,
    materials; compared with a tolerance when the content hash differs, e.g. on another
    Blender), the points' faces (object and polygon), or the emission at the points."""
    from hirad.core import validation

    path = reference_path(name, directory)
    regenerate = (f"; run `bash tools/make-validation.sh {name}` to make a new reference "
                  f"(docs/validation.md)")
    if not os.path.exists(path):
        raise StaleReference(f"{path} is missing{regenerate}")
    with np.load(path) as data:
        ref = {key: data[key] for key in data.files}
    if int(ref["format"]) != FORMAT:
        raise StaleReference(f"{name}: stored format {int(ref['format'])}, expected {FORMAT}"
                             f"{regenerate}")
    exported = result.exported
    if str(ref["content_hash"]) != result.content_hash:
        centroid, area, reflectance, emission = face_signature(exported)
        if len(area) != len(ref["face_area"]):
            raise StaleReference(f"{name}: the scene exports {len(area)} faces, the reference "
                                 f"has {len(ref['face_area'])}{regenerate}")
        for what, now, then, tol in (("centroid", centroid, ref["face_centroid"], 1e-5),
                                     ("area", area, ref["face_area"], 1e-5),
                                     ("reflectance", reflectance, ref["face_reflectance"], 1e-5),
                                     ("emission", emission, ref["face_emission"], 1e-4)):
            bad = np.flatnonzero(np.any(np.abs(np.reshape(now, (len(area), -1)) - np.reshape(
                then, (len(area), -1))) > tol * np.maximum(1.0, np.abs(then).reshape(
                    len(area), -1)), axis=1))
            if len(bad):
                raise StaleReference(f"{name}: face {int(bad[0])} ({len(bad)} faces) has "
                                     f"another {what} than the reference's{regenerate}")
    face_id = ref["face_id"].astype(np.int64)
    names = [s.name for s in exported.sources]
    stored_names = [str(n) for n in ref["objects"]]
    if face_id.max() >= exported.num_faces or \
            [names[c] for c in exported.face_chunk[face_id]] != \
            [stored_names[i] for i in ref["object_index"]] or \
            not np.array_equal(exported.face_polygon[face_id], ref["polygon"]):
        raise StaleReference(f"{name}: the probe points' faces (object, polygon) are not the "
                             f"scene's{regenerate}")
    points = ref["points"].astype(np.float64)
    emission = exported.emission[face_id] + validation.light_emission_at(
        lights, exported, face_id, points)
    sun = validation.light_emission_at(lights, exported, face_id, points, sun=True)
    for what, now, then in (("emission", emission, ref["emission"]), ("direct sun", sun,
                                                                      ref["sun"])):
        scale = max(float(np.abs(then).max()), 1e-12)
        if np.abs(now - then).max() > 1e-4 * scale:
            raise StaleReference(f"{name}: the {what} at the probe points differs from the "
                                 f"reference's (painted lights or suns changed){regenerate}")
    ref["points"] = points
    ref["face_id"] = face_id
    return ref


def main(argv):
    parser = argparse.ArgumentParser(prog="make_validation.py")
    parser.add_argument("names", nargs="*", help=f"states (default all: {', '.join(STATES)})")
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                        help="Cycles samples per point, both bakes together")
    parser.add_argument("--points", type=int, default=DEFAULT_POINTS,
                        help="about how many probe points over the scene")
    parser.add_argument("--out", default=DATA_DIR, help="folder for <name>.npz")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in STATES]
    if unknown:
        raise SystemExit(f"make_validation.py: unknown state(s) {unknown}; known: "
                         f"{list(STATES)}")
    enable_addon()
    for name in args.names or list(STATES):
        fields = make_reference(STATES[name], args.samples, args.points)
        path = save_reference(fields, args.out)
        print(f"{name}: wrote {path} ({os.path.getsize(path) / 1024:.0f} KiB)", flush=True)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
