"""HiRad against the stored Cycles references of tests/data/validation/ (docs/validation.md).

For each validation state (tools/make_validation.py, STATES) the sample is solved at its own
settings through the add-on (hirad.solve, then hirad.update_lights by NAIVE, AR and FE for a
painted state), HiRad's reflected radiance B - E is evaluated at the stored probe points
(radiosity_at with the final gather, and the reconstruction), and compared with Cycles by
the measure of addon/core/validation.py: the area-weighted relative L2 outside the 3 cm edge
band, and each face's reflected power ratio. A painted state also compares AR and FE with
NAIVE on the reflected light (both final-gathered), at the same points.

The bounds are the values measured when the references were made plus a small margin: the
test fails when HiRad gets worse, not when it misses the product's targets (printed beside
them: <= 3% from Cycles, every face within 1.5%, AR <= 2% and FE <= 3% from NAIVE). A
reference that no longer matches its scene fails with how to make a new one.
"""

import os
import sys

import bpy
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))

import make_validation  # noqa: E402  (tools/, put on the path above)

TARGET_CYCLES = 0.03
TARGET_FACE = 0.015
TARGET_UPDATE = {"AR": 0.02, "FE": 0.03}

# Bounds: the values measured with the stored references (docs/validation.md) plus a margin
# (0.5 points on the gathered rel. L2, 1 on the reconstructed one and on the worst face, 0.3
# on AR / FE against NAIVE). Per state and method: (rel. L2 gathered, rel. L2 reconstructed,
# the worst face power ratio's distance from 1).
BOUNDS = {
    ("cornell", "BASE"): (0.020, 0.080, 0.026),  # 1.50%, 6.92%, 0.9843
    ("cornell_painted", "NAIVE"): (0.021, 0.077, 0.024),  # 1.58%, 6.67%, 1.0134
    ("cornell_painted", "AR"): (0.023, 0.093, 0.020),  # 1.80%, 8.30%, 0.9900
    ("cornell_painted", "FE"): (0.032, 0.111, 0.033),  # 2.69%, 10.06%, 1.0221
    ("office", "NAIVE"): (0.019, 0.041, 0.016),  # 1.36%, 3.02%, 0.9945
    ("office", "AR"): (0.019, 0.037, 0.014),  # 1.31%, 2.69%, 0.9966
    ("office", "FE"): (0.023, 0.057, 0.024),  # 1.75%, 4.67%, 0.9861
    ("window_room", "NAIVE"): (0.020, 0.046, 0.022),  # 1.46%, 3.54%, 1.0115
    ("window_room", "AR"): (0.020, 0.054, 0.024),  # 1.45%, 4.35%, 1.0140
    ("window_room", "FE"): (0.022, 0.061, 0.026),  # 1.67%, 5.08%, 0.9847
}
# AR and FE against NAIVE on the reflected light, both final-gathered, per painted state.
UPDATE_BOUNDS = {
    "cornell_painted": {"AR": 0.014, "FE": 0.024},  # 1.10%, 2.09%
    "office": {"AR": 0.012, "FE": 0.014},  # 0.83%, 1.09%
    "window_room": {"AR": 0.006, "FE": 0.011},  # 0.30%, 0.76%
}
# The references' noise (rel. L2 of the mean of the two bakes, outside the band).
NOISE_BOUND = 0.02

ROWS = []  # the table, printed after the last state


def methods(state):
    return ("NAIVE", "AR", "FE") if state.painted else ("BASE",)


def evaluate(state):
    """{method: (result, lights, reference)} for one state, each from its own fresh solve."""
    from hirad.core import validation  # noqa: F401  (the add-on is enabled by conftest)

    out = {}
    for method in methods(state):
        make_validation.open_state(state)
        result = make_validation.solve_state(state, "NAIVE" if method == "BASE" else method)
        lights = make_validation.desired_lights(state, result)
        reference = make_validation.load_reference(state.name, result, lights)
        out[method] = (result, lights, reference)
    return out


def print_table():
    print("\n| state | method | rel. L2 gathered | rel. L2 reconstructed | worst face (ratio) | "
          "power | vs NAIVE (gathered) |")
    print("|---|---|---|---|---|---|---|")
    for row in ROWS:
        print(row)
    print(f"targets: rel. L2 <= {TARGET_CYCLES:.0%}, every face within {TARGET_FACE:.1%}, "
          f"AR <= {TARGET_UPDATE['AR']:.0%} and FE <= {TARGET_UPDATE['FE']:.0%} from NAIVE")


@pytest.mark.parametrize("name", list(make_validation.STATES))
def test_hirad_matches_the_stored_cycles_reference(name):
    from hirad.core import validation

    state = make_validation.STATES[name]
    if not os.path.exists(os.path.join(make_validation.SAMPLES_DIR, state.blend)):
        pytest.skip(f"blend_samples/{state.blend} is missing: run blend_samples/make_samples.py")
    solved = evaluate(state)
    failures, gathered = [], {}
    for method, (result, lights, ref) in solved.items():
        values = {g: make_validation.hirad_reflected(result, lights, ref["face_id"],
                                                     ref["points"], gather=g)
                  for g in (True, False)}
        gathered[method] = (values[True], ref)
        cycles = ref["reference"].astype(np.float64)
        on = [validation.compare(values[g], cycles, ref["weight"], ref["face_id"], ref["band"])
              for g in (True, False)]
        vs_naive = ""
        if method in TARGET_UPDATE:
            naive = gathered["NAIVE"][0]
            update = validation.relative_l2(values[True], naive,
                                            np.where(ref["band"], 0.0, ref["weight"]))
            vs_naive = f"{update:.2%} (target {TARGET_UPDATE[method]:.0%})"
            if update > UPDATE_BOUNDS[name][method]:
                failures.append(f"{method} {update:.2%} from NAIVE > "
                                f"{UPDATE_BOUNDS[name][method]:.1%}")
        ROWS.append(f"| {name} | {method} | {on[0].rel_l2:.2%} | {on[1].rel_l2:.2%} | "
                    f"{on[0].worst_ratio:.4f} (face {on[0].worst_face}) | {on[0].power:.4f} | "
                    f"{vs_naive} |")
        bound = BOUNDS[name, method]
        for what, value, limit in (("gathered rel. L2", on[0].rel_l2, bound[0]),
                                   ("reconstructed rel. L2", on[1].rel_l2, bound[1]),
                                   ("worst face power ratio - 1",
                                    abs(on[0].worst_ratio - 1.0), bound[2])):
            if not value <= limit:
                failures.append(f"{method}: {what} {value:.2%} > {limit:.1%}")
        # The final gather is the better answer.
        if not on[0].rel_l2 < on[1].rel_l2:
            failures.append(f"{method}: gathered {on[0].rel_l2:.2%} not below reconstructed "
                            f"{on[1].rel_l2:.2%}")
    print(f"\n{name}: reference {int(ref['samples'])} samples (Blender {ref['blender']}, "
          f"{ref['date']}), noise {float(ref['noise']):.2%}, {len(ref['weight'])} points "
          f"({int(ref['band'].sum())} in the edge band)")
    for row in ROWS[-len(solved):]:
        print(row)
    if name == list(make_validation.STATES)[-1]:
        print_table()
    assert float(ref["noise"]) < NOISE_BOUND
    assert not failures, f"{name}: " + "; ".join(failures)


def test_a_changed_scene_is_not_compared_with_a_stale_reference():
    """Moving a wall changes the exported faces: loading the reference must refuse, and say
    how to make a new one."""
    state = make_validation.STATES["cornell"]
    if not os.path.exists(make_validation.reference_path(state.name)):
        pytest.skip("no stored reference for 'cornell'")
    make_validation.open_state(state)
    bpy.data.objects["back_wall"].location.y += 0.01
    result = make_validation.solve_state(state)
    with pytest.raises(make_validation.StaleReference, match="make-validation.sh cornell"):
        make_validation.load_reference(state.name, result, [])


FINE_EPSILON = 1e-4


def test_refining_the_cornell_solution_brings_it_closer_to_cycles():
    """The Cornell base state at the sample's settings and at bf_epsilon 1e-4: the finer
    solution is closer to the stored reference, reconstructed and gathered (so the error is
    HiRad's discretisation, not a mismatch of the two models)."""
    from hirad.core import validation

    state = make_validation.STATES["cornell"]
    errors = {}
    for label, settings in (("sample", {}), ("fine", {"quality": "CUSTOM", "bf_epsilon":
                                                      FINE_EPSILON, "visibility_rays": 16})):
        props = make_validation.open_state(state)
        for key, value in settings.items():
            setattr(props, key, value)
        result = make_validation.solve_state(state)
        ref = make_validation.load_reference(state.name, result, [])
        weight = np.where(ref["band"], 0.0, ref["weight"])
        errors[label] = [validation.relative_l2(make_validation.hirad_reflected(
            result, [], ref["face_id"], ref["points"], gather=g), ref["reference"], weight)
            for g in (True, False)]
        print(f"\ncornell, {label} ({result.stats['elements']} elements): rel. L2 gathered "
              f"{errors[label][0]:.2%}, reconstructed {errors[label][1]:.2%}")
    assert errors["fine"][1] < 0.6 * errors["sample"][1]
    assert errors["fine"][0] < errors["sample"][0]
