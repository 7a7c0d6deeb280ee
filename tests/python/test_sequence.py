"""addon/core/sequence.py: frame ranges, file names, Blender's image-user frame rule, and the
sequence loop on the real solver (frames against naive, chunks against one run)."""

import os

import numpy as np
import pytest

import _hirad
from core.lights import DesiredLight
from core.sequence import (FrameInputs, FrameRange, PlannedFrame, SequenceError,
                           SequenceRunner, frame_path, frame_plan, image_user_frame,
                           parse_frames, playback_image_user, sequence_frame_path)

SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")
SETTINGS = dict(bf_epsilon=3e-3)  # test_dynamic's
LIGHT = np.array([8.0, 8.0, 6.0])
BACK_Z = 559.2  # the Cornell back wall, mm


def test_parse_frames():
    assert parse_frames("1:240") == FrameRange(1, 240, 1)
    assert parse_frames(" 10 : 20 : 5 ").frames == [10, 15, 20]
    assert parse_frames("-3:2:2").frames == [-3, -1, 1]
    assert len(FrameRange(1, 240, 7)) == len(range(1, 241, 7)) == 35
    for bad in ("1-10", "1:", "a:b", "1:10:0", "1:10:-1"):
        with pytest.raises(SequenceError):
            parse_frames(bad)
    with pytest.raises(SequenceError, match="before frame start"):
        FrameRange(5, 4)


def test_frame_plan_replays_the_frames_before_a_chunk():
    plan = frame_plan(FrameRange(7, 11, 2), sequence_start=1)
    assert plan == [PlannedFrame(1, False), PlannedFrame(3, False), PlannedFrame(5, False),
                    PlannedFrame(7, True), PlannedFrame(9, True), PlannedFrame(11, True)]
    assert frame_plan(FrameRange(1, 3)) == [PlannedFrame(f, True) for f in (1, 2, 3)]
    with pytest.raises(SequenceError, match="not a frame of the sequence"):
        frame_plan(FrameRange(6, 11, 2), sequence_start=1)
    with pytest.raises(SequenceError, match="after the chunk"):
        frame_plan(FrameRange(1, 5), sequence_start=3)


def test_file_names():
    assert frame_path("/out", "Floor", 7, "exr") == os.path.join("/out", "Floor", "0007.exr")
    assert frame_path("/out", "Floor", 12345, ".npy").endswith("12345.npy")
    assert sequence_frame_path("/m/sun_0001.png", 42) == "/m/sun_0042.png"
    assert sequence_frame_path("//m/v2_shot_001.exr", 7) == "//m/v2_shot_007.exr"
    with pytest.raises(SequenceError, match="no frame number"):
        sequence_frame_path("/m/mask.png", 3)


def test_image_user_frame_is_blenders_rule():
    # BKE_image_user_frame_get: n = cfra - start + 1, clamped to [0, duration] (or wrapped
    # when cyclic), plus the offset.
    assert image_user_frame(1, 1, 0, 10) == 1
    assert image_user_frame(5, 1, 0, 10) == 5
    assert image_user_frame(15, 1, 0, 10) == 10  # held on the last image
    assert image_user_frame(-3, 1, 0, 10) == 0
    assert image_user_frame(15, 1, 0, 10, cyclic=True) == 5
    assert image_user_frame(10, 1, 0, 10, cyclic=True) == 10
    assert image_user_frame(7, 1, 0, 0) == 0
    assert image_user_frame(30, 21, 100, 50) == 110
    # The playback settings show file F at scene frame F over the baked range.
    start, offset, duration = playback_image_user(12, 40)
    assert [image_user_frame(f, start, offset, duration) for f in (12, 13, 39, 40)] == \
        [12, 13, 39, 40]


# --- the loop on the solver -----------------------------------------------------------------


def cornell_scene():
    scene, info = _hirad.load_obj(os.path.join(SCENES_DIR, "cornell_box.obj"))
    face = {n: scene.mesh_range(i)["first_face"] for i, n in enumerate(info["mesh_names"])}
    return scene, face


def window_at(frame):
    """A 150 x 120 mm window light sliding 40 mm per frame across the back wall, brighter
    each frame: both its shape and its emission change."""
    x0 = 100.0 + 40.0 * frame
    polygon = np.array([[x0, 200, BACK_Z], [x0 + 150, 200, BACK_Z], [x0 + 150, 320, BACK_Z],
                        [x0, 320, BACK_Z]])
    return polygon, LIGHT * (1.0 + 0.1 * frame)


class Recorder:
    """The glue of a SequenceRunner on the Cornell box: frame -> lights, and face_radiosity
    as the 'file' of each written frame."""

    def __init__(self, geometry_changes_at=None):
        self.scene, self.face = cornell_scene()
        self.written = {}
        self.geometry_changes_at = geometry_changes_at
        self.solvers_made = 0

    def read_frame(self, frame):
        polygon, emission = window_at(frame)
        light = DesiredLight(self.face["back_wall"], "polygon", emission, polygon=polygon)
        changed = self.geometry_changes_at is not None and frame >= self.geometry_changes_at
        return FrameInputs([light], "moved" if changed else "base")

    def make_solver(self, inputs):
        self.solvers_made += 1
        return _hirad.Solver(self.scene, **SETTINGS)

    def write_frame(self, frame, solver):
        self.written[frame] = solver.face_radiosity().copy()
        return [f"frame{frame}"]


def run(frames, method, sequence_start=None, **kwargs):
    glue = Recorder(**kwargs)
    runner = SequenceRunner(glue.read_frame, glue.make_solver, glue.write_frame, method)
    records = list(runner.run(frame_plan(frames, sequence_start)))
    return glue, records


def naive_at(frame):
    scene, face = cornell_scene()
    polygon, emission = window_at(frame)
    solver = _hirad.Solver(scene, **SETTINGS)
    solver.add_light(face["back_wall"], polygon, emission, method="naive")
    return solver


def face_areas(solver, num_faces):
    el = solver.elements()
    roots = el["parent"] < 0
    areas = np.zeros(num_faces)
    np.add.at(areas, el["face"][roots], el["area"][roots])
    return areas


def face_error(a, b, areas):
    return float(np.sqrt(np.sum(areas[:, None] * (a - b) ** 2)
                         / np.sum(areas[:, None] * b ** 2)))


# Bounds: test_dynamic's (the AR 2%, FE 5% of one update against naive). Each frame
# here is one update from the previous frame's state (a removal and an addition).
@pytest.mark.parametrize("method, bound", [("ar", 0.02), ("fe", 0.05)])
def test_every_frame_matches_a_naive_solve_of_that_frame(method, bound):
    glue, records = run(FrameRange(0, 4), method)
    assert [r.method for r in records] == ["naive"] + [method] * 4
    assert [r.resolved for r in records] == [True, False, False, False, False]
    assert all(r.added == 1 and r.lights == 1 for r in records)
    assert [r.removed for r in records] == [0, 1, 1, 1, 1]
    areas = None
    for frame, got in glue.written.items():
        reference = naive_at(frame)
        want = reference.face_radiosity()
        areas = face_areas(reference, len(want)) if areas is None else areas
        err = face_error(got, want, areas)
        print(method, frame, "error vs naive", err)
        if frame == 0:
            assert err < 1e-12  # the first frame is the naive solve itself
        else:
            assert err < bound
    # The frames differ: the light moved and brightened (each frame changes > 1%).
    frames = sorted(glue.written)
    for a, b in zip(frames, frames[1:]):
        assert face_error(glue.written[a], glue.written[b], areas) > 0.01


@pytest.mark.parametrize("method", ["ar", "fe"])
def test_chunks_equal_one_run(method):
    whole, _ = run(FrameRange(0, 5), method)
    first, _ = run(FrameRange(0, 2), method)
    second, records = run(FrameRange(3, 5), method, sequence_start=0)
    assert [r.written for r in records] == [False, False, False, True, True, True]
    assert sorted(first.written) == [0, 1, 2] and sorted(second.written) == [3, 4, 5]
    for frame, values in {**first.written, **second.written}.items():
        np.testing.assert_array_equal(values, whole.written[frame])  # bit for bit
    # Without the replay the chunk's state differs (so the replay is what makes it equal).
    alone, _ = run(FrameRange(3, 5), method)
    assert not np.array_equal(alone.written[4], whole.written[4])


def test_naive_method_re_solves_every_frame():
    glue, records = run(FrameRange(0, 2), "naive")
    assert [r.method for r in records] == ["naive"] * 3
    np.testing.assert_allclose(glue.written[2], naive_at(2).face_radiosity(), rtol=0,
                               atol=1e-9 * np.abs(glue.written[2]).max())


def test_a_geometry_change_builds_a_new_solver():
    glue, records = run(FrameRange(0, 3), "fe", geometry_changes_at=2)
    assert [r.resolved for r in records] == [True, False, True, False]
    assert [r.method for r in records] == ["naive", "fe", "naive", "fe"]
    assert glue.solvers_made == 2
    np.testing.assert_allclose(glue.written[2], naive_at(2).face_radiosity(), rtol=0,
                               atol=1e-9 * np.abs(glue.written[2]).max())


def test_dilation_plan_equals_dilate():
    from core.lightmap import dilate
    from core.sequence import DilationPlan

    rng = np.random.default_rng(3)
    mask = np.zeros((40, 50), bool)
    mask[5:20, 8:30] = True
    mask[25:38, 35:48] = rng.random((13, 13)) > 0.3
    image = np.where(mask[..., None], rng.random((40, 50, 3)), 0).astype(np.float32)
    for margin in (0, 1, 4, 30):
        want, filled = dilate(image, mask, margin)
        plan = DilationPlan(mask, margin)
        got = plan.apply(image.copy())
        np.testing.assert_array_equal(plan.filled, filled)
        np.testing.assert_allclose(got[filled], want[filled], rtol=1e-6, atol=0)
        np.testing.assert_array_equal(got[mask], image[mask])  # sampled texels untouched
