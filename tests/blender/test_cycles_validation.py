"""HiRad against Cycles on the Cornell sample.

Cycles bakes the reflected radiance B - E (DIFFUSE, DIRECT + INDIRECT + COLOR; the settings of
the reference README, "Cycles as a reference": Diffuse BSDF materials, black world, no
denoiser, no adaptive sampling, no clamping, 32 diffuse bounces, the emitter made one-sided)
at the vertices of a probe grid, 6 x 6 cells on every face of the solution
(tools/cycles_reference.py, ProbeGrid); HiRad gives B - E at the same points
(`solver.radiosity_at` minus the faces' emission). The error is the area-weighted relative L2
over the probe's interior vertices (border ones lie on edges), RGB combined, the metric of
bench_solve.

Measured on the 2-core machine (25 interior points on each of the 18 lit faces, 445 of them
visible: the 30 under the blocks get no light in Cycles and are left out):

| HiRad settings | elements | rel. L2 vs Cycles |
|---|---|---|
| MEDIUM (the samples' default: bf_epsilon 3e-3, 16 rays) | 3,356 | 9.4% |
| bf_epsilon 1e-3, 16 rays | 6,352 | 7.4% |
| bf_epsilon 3e-4, 16 rays | 13,736 | 6.3% |
| bf_epsilon 1e-4, 16 rays | 21,392 | 4.2% |

With the final gather at the points (`radiosity_at(..., gather=True)`) instead of the smooth
reconstruction: 1.2% at MEDIUM, 0.9% at bf_epsilon 1e-4 (reflected power 0.994 and 0.997 of
Cycles'; per face 0.983-1.037 and 0.983-1.012).

The table's and the gather's figures before the solve's transport correction gave a partly
blocked link from a patch with children the leaf's own visibility of its light (native/src/
refine.cpp, radiosityCorrelated): 9.4% / 7.4% / 6.3% / 4.2%; gathered 2.0% and 1.0%, power
0.981 and 0.994 (per face 0.960-1.012 and 0.977-1.007). Since (this test's 2 x 2048 samples):
MEDIUM 7.7% and 4.3% at 1e-4 reconstructed.

against a Cycles bake of 2 x 4096 samples per point (noise 0.51% for their mean); this test's
own 2 x 2048 samples give 9.46% and 4.26%. The pointwise ratio HiRad / Cycles spreads by
+-10-20% at MEDIUM (piecewise-constant elements and their reconstruction), and the error falls
steadily as bf_epsilon falls, so it is HiRad's discretisation, not a mismatch of the two
models. Part of it was a bias: HiRad's total reflected power was 6.0% below Cycles' at MEDIUM
and 2.5% below at 1e-4 (3.5% and 1.3% since), and Cycles gives 1.0002 of the exact
B - E = E rho / (1 - rho) in a closed furnace box. Most of it was the solution's: the floor,
dark where a block hides it or shades it, sent its mean radiosity times its links' mean
visibility, the dark parts counted twice (the closed box absorbed 0.981 of what it emitted,
tests/python/test_energy.py; 1.000 since). What remains is mostly the reconstruction's: the
empty box (no blocks) loses the same with 0, 16 or 64 shadow rays alike. So the test asserts
the fine solution under 5%, MEDIUM under 11%, that refining brings HiRad closer to Cycles, and
the power bias within bounds.

Cycles noise: two bakes of SAMPLES per point with different seeds; their difference gives the
noise of one bake, 1.0% at 2048 samples, so the mean's 0.7% moves a 4.2% error by
sqrt(4.2^2 + 0.7^2) - 4.2 = 0.06 points. The test checks that noise level itself.
Run time of this file about 35 s on the idle 2-core machine (four bakes of 931 vertices,
5-8 s each; five solves), 2-3 times that when other jobs share the cores.
"""

import os
import sys

import bpy
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, os.path.join(ROOT, "blend_samples"))

import cycles_reference  # noqa: E402  (tools/, put on the path above)
import make_samples  # noqa: E402  (blend_samples/)

SAMPLE = os.path.join(ROOT, "blend_samples", "cornell_box.blend")
SAMPLES = 2048
GRID = 6
FINE_EPSILON = 1e-4


def open_sample():
    bpy.ops.wm.open_mainfile(filepath=SAMPLE)
    props = bpy.context.scene.hirad
    if hasattr(props, "paint_on_solve"):
        props.paint_on_solve = False  # the base lighting: Cycles sees no painted lights
    return props


def solve(props, **settings):
    """Solves with scene.hirad `settings`; the SolveResult."""
    from hirad.blender.session import SESSION

    for name, value in settings.items():
        setattr(props, name, value)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert not SESSION.result.solver.lights()  # the base lighting only
    return SESSION.result


def reflected(result, probe, gather=False):
    """(P, 3) HiRad's B - E at the probe's points: radiosity_at (the smooth reconstruction, or
    with `gather` the final gather at each point) less the faces' emission."""
    radiance = result.solver.radiosity_at(probe.face_id, probe.points, gather=gather)
    return radiance - result.exported.emission[probe.face_id]


def face_power_ratios(probe, weight, hirad, cycles):
    """{face id: HiRad's reflected power / Cycles'} over the probe's visible points of each
    face (area-weighted sums, RGB summed)."""
    out = {}
    for face in np.unique(probe.face_id[weight > 0]):
        w = (weight * (probe.face_id == face))[:, None]
        out[int(face)] = float(np.sum(w * hirad)) / float(np.sum(w * cycles))
    return out


@pytest.mark.skipif(not os.path.exists(SAMPLE), reason="blend_samples/cornell_box.blend is "
                    "missing: run blend_samples/make_samples.py")
def test_cornell_sample_matches_cycles():
    props = open_sample()
    medium = solve(props, quality="MEDIUM")
    fine = solve(props, quality="CUSTOM", bf_epsilon=FINE_EPSILON, visibility_rays=16)
    assert fine.content_hash == medium.content_hash  # the same faces, so the same face ids
    probe = cycles_reference.ProbeGrid(medium, n=GRID)
    hirad_medium = reflected(medium, probe)
    hirad_fine = reflected(fine, probe)

    assert cycles_reference.make_emission_one_sided(bpy.data.materials) == 1  # the light
    bakes = [probe.bake_cycles(SAMPLES, seed) for seed in (0, 1)]
    noise = cycles_reference.relative_l2(bakes[0], bakes[1], probe.weight) / np.sqrt(2)
    cycles = 0.5 * (bakes[0] + bakes[1])
    reference_noise = noise / np.sqrt(2)
    visible = cycles.max(axis=1) > 0  # points under the blocks get no light at all
    weight = probe.weight * visible
    error_medium = cycles_reference.relative_l2(hirad_medium, cycles, weight)
    error_fine = cycles_reference.relative_l2(hirad_fine, cycles, weight)
    print(f"\nCycles {SAMPLES} x 2 samples at {int((weight > 0).sum())} points "
          f"({int((probe.weight > 0).sum() - (weight > 0).sum())} hidden): noise of one bake "
          f"{noise:.2%}, of the mean {reference_noise:.2%}")
    print(f"HiRad MEDIUM ({medium.stats['elements']} elements): rel. L2 {error_medium:.2%}")
    print(f"HiRad bf_epsilon {FINE_EPSILON} ({fine.stats['elements']} elements): rel. L2 "
          f"{error_fine:.2%}")
    gathered = [reflected(result, probe, gather=True) for result in (medium, fine)]
    gathered_errors = [cycles_reference.relative_l2(g, cycles, weight) for g in gathered]
    gathered_power = [float(np.sum(weight[:, None] * g)) / float(np.sum(weight[:, None] * cycles))
                      for g in gathered]
    print(f"final gather: rel. L2 MEDIUM {gathered_errors[0]:.2%}, fine {gathered_errors[1]:.2%}; "
          f"reflected power / Cycles' {gathered_power[0]:.4f}, {gathered_power[1]:.4f}")
    for name, g in zip(("MEDIUM", "fine"), gathered):
        ratios = face_power_ratios(probe, weight, g, cycles)
        print(f"final gather, {name}: reflected power / Cycles' per face " + ", ".join(
            f"{face} {ratio:.3f}" for face, ratio in ratios.items()))

    assert reference_noise < 0.01  # measured 0.73%: well below the 5% bound
    assert error_fine < 0.05  # measured 4.3%
    assert error_medium < 0.11  # measured 7.7%
    assert error_fine < 0.6 * error_medium  # refining converges towards Cycles (0.56)
    # Reflected power over the surfaces (area-weighted sums): measured HiRad / Cycles 0.965 at
    # MEDIUM and 0.987 when fine (the bias of the docstring).
    power = [float(np.sum(weight[:, None] * h)) / float(np.sum(weight[:, None] * cycles))
             for h in (hirad_medium, hirad_fine)]
    print(f"reflected power HiRad / Cycles: MEDIUM {power[0]:.4f}, fine {power[1]:.4f}")
    assert 0.92 < power[0] < 1.02 and 0.96 < power[1] < 1.02
    assert abs(power[1] - 1) < abs(power[0] - 1)
    # The final gather (radiosity_at(..., gather=True)): measured 1.2% at MEDIUM and 0.9% fine,
    # reflected power 0.994 and 0.997 of Cycles'.
    assert gathered_errors[0] < 0.03 and gathered_errors[1] < 0.02
    assert all(0.97 < p < 1.02 for p in gathered_power)


LIGHT_SAMPLES = 2048


def emission_free(probe, result):
    """(P,) bool: probe points where no painted light emits (so B - E = B there): off the
    back wall, or on it where the blob's mask is 0 and more than 1 cm from the window."""
    back = bpy.data.objects["back_wall"]
    back_face = int(result.exported.chunk_faces[
        [s.name for s in result.exported.sources].index("back_wall")])
    mask = back.hirad.emit_mask
    width, height = mask.size
    pixels = np.empty(width * height * mask.channels, np.float32)
    mask.pixels.foreach_get(pixels)
    coverage = pixels.reshape(height, width, -1)[..., :3].max(axis=2)
    col = np.clip((probe.uv[:, 0] * width).astype(int), 0, width - 1)
    row = np.clip((probe.uv[:, 1] * height).astype(int), 0, height - 1)
    x, z = probe.points[:, 0], probe.points[:, 2]
    (x0, x1), (z0, z1), margin = make_samples.WINDOW_X, make_samples.WINDOW_Z, 0.01
    window = (x > x0 - margin) & (x < x1 + margin) & (z > z0 - margin) & (z < z1 + margin)
    on_back = probe.face_id == back_face
    return ~on_back | ((coverage[row, col] == 0) & ~window), on_back


@pytest.mark.skipif(not os.path.exists(SAMPLE) or not hasattr(bpy.types, "HIRAD_OT_update_lights"),
                    reason="needs blend_samples/cornell_box.blend and hirad.update_lights")
def test_painted_lights_match_cycles():
    """The window stencil and the blob mask, applied by NAIVE, AR and FE, against Cycles with
    the same lights as Cycles emitters (cycles_reference.add_painted_lights: the panes as
    emitting quads 0.5 mm in front of the wall that reflect like it, the blob as an emitting
    image texture on the wall). Compared where no painted light emits (B - E = B there; the
    wall behind the panes, in their shadow in Cycles, is left out).

    Measured (MEDIUM, 2 x 2048 samples, noise of the mean 1.7%, 436 points):

    | method | rel. L2 vs Cycles | reflected power / Cycles' |
    |---|---|---|
    | NAIVE | 8.6% | 0.973 |
    | AR    | 13.5% | 0.960 |
    | FE    | 17.5% | 0.926 |

    Naive is as close to Cycles as the base lighting is (9.4%, above). AR and FE move 2.4% and
    3.1% from naive in the demo's metric (B over all faces, where the lamp's emission weighs
    most) but 5 and 9 points further from Cycles in this one (reflected light only): the
    light they add travels over the base solution's coarser links, and FE loses 7% of the
    reflected power (the coarse-link loss of the base lighting, made larger). The bounds are
    these values plus room for the Cycles noise; naive must stay the closest.

    Since (the same run's settings; reconstructed / final-gathered, rel. L2 and power):
    NAIVE 6.4% / 7.1%, 1.021 / 1.050; AR 8.6% / 5.4%, 1.009 / 1.036; FE 9.5% / 5.2%, 1.007 /
    1.034, and AR / FE against naive, gathered, 2.2% / 2.6% (1.4% / 1.9% before). Before the
    solve's transport correction gave partly blocked links from sources with children the
    leaves' own visibility (native/src/refine.cpp, radiosityCorrelated): NAIVE 6.4% / 5.6%,
    0.985 / 1.030; AR 8.7% / 4.8%, 0.986 / 1.026; FE 9.8% / 4.8%, 0.985 / 1.024. With the
    painted lights HiRad reflected more than Cycles already, gathered, and the loss that fix
    removes had hidden part of that excess (without the painted lights it is 0.994 of
    Cycles' now): its cause is not known yet (a closed Cornell box with the blob as a mask
    light absorbs 1.007-1.014 of what it emits, 1.004-0.998 without it).
    """
    props = open_sample()
    results = {}
    for method in ("NAIVE", "AR", "FE"):
        base = solve(props, quality="MEDIUM")
        assert bpy.ops.hirad.update_lights(method=method) == {"FINISHED"}
        assert len(base.solver.lights()) == 7
        results[method] = base
    made, _ = cycles_reference.add_painted_lights(bpy.context)
    assert len(made) == 1  # the stencil's copy
    cycles_reference.make_emission_one_sided(bpy.data.materials)
    probe = cycles_reference.ProbeGrid(results["AR"], n=GRID, uv_map="UVMap", keep=made)
    free, on_back = emission_free(probe, results["AR"])
    bakes = [probe.bake_cycles(LIGHT_SAMPLES, seed) for seed in (0, 1)]
    noise = cycles_reference.relative_l2(bakes[0], bakes[1], probe.weight * free) / np.sqrt(2)
    cycles = 0.5 * (bakes[0] + bakes[1])
    weight = probe.weight * free * (cycles.max(axis=1) > 0)
    errors, powers, gathered_errors, gathered_values = {}, {}, {}, {}
    for method, result in results.items():
        hirad = reflected(result, probe)
        errors[method] = cycles_reference.relative_l2(hirad, cycles, weight)
        others = cycles_reference.relative_l2(hirad, cycles, weight * ~on_back)
        powers[method] = float(np.sum(weight[:, None] * hirad)) / float(
            np.sum(weight[:, None] * cycles))
        print(f"\n{method}: rel. L2 vs Cycles {errors[method]:.2%} ({others:.2%} off the back "
              f"wall), reflected power / Cycles' {powers[method]:.4f}, "
              f"{result.stats['elements']} elements")
        gathered = reflected(result, probe, gather=True)
        gathered_errors[method] = cycles_reference.relative_l2(gathered, cycles, weight)
        gathered_values[method] = gathered
        gathered_power = float(np.sum(weight[:, None] * gathered)) / float(
            np.sum(weight[:, None] * cycles))
        print(f"{method} final gather: rel. L2 vs Cycles {gathered_errors[method]:.2%}, "
              f"reflected power / Cycles' {gathered_power:.4f}")
    print(f"points {int((weight > 0).sum())}, Cycles noise of the mean {noise / np.sqrt(2):.2%}")
    assert noise / np.sqrt(2) < 0.025  # measured 1.7%
    assert errors["NAIVE"] < 0.10 and errors["AR"] < 0.15 and errors["FE"] < 0.195
    assert errors["NAIVE"] <= min(errors["AR"], errors["FE"]) + 0.01
    assert 0.95 < powers["NAIVE"] < 1.035 and 0.90 < powers["FE"] < 1.02
    # The final gather at the points: closer to Cycles than the reconstruction by AR and FE
    # (measured 5.4% / 5.2% against 8.6% / 9.5%); naive's 7.1% against 6.4% since the excess
    # of the docstring shows (5.6% before).
    for method in results:
        if method != "NAIVE":
            assert gathered_errors[method] < errors[method]
        assert gathered_errors[method] < 0.075
    # AR and FE against naive on the reflected light, both final-gathered: measured 1.44% and
    # 1.89% (the reconstructions differ by 6.9% and 7.6%) before the fix of the docstring,
    # AR 2.17% and FE 2.58% since: naive's solve has the leaves' own visibility for the
    # lights' links, an update's correction keeps the links' (tests/python/test_dynamic.py).
    for method, bound in (("AR", 0.025), ("FE", 0.03)):
        update_error = cycles_reference.relative_l2(gathered_values[method],
                                                    gathered_values["NAIVE"], weight)
        print(f"{method} against NAIVE, final-gathered: rel. L2 {update_error:.2%}")
        assert update_error < bound
