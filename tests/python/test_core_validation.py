"""core.validation: the error measure of the validation states, the emission of painted lights
at points, the edge band. Expected numbers are worked by hand in each test."""

import types

import numpy as np
import pytest

from core import validation
from core.lights import DesiredLight


def test_relative_l2_is_area_weighted_over_rgb():
    # Two points, weights 1 and 3. Reference (1, 1, 1) and (2, 0, 0); HiRad off by 0.1 on every
    # channel of the first and by 0.2 on the red of the second.
    # num = 1 * 3 * 0.01 + 3 * 0.04 = 0.15; den = 1 * 3 + 3 * 4 = 15; sqrt(0.01) = 0.1.
    reference = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0]])
    values = reference + np.array([[0.1, 0.1, 0.1], [0.2, 0.0, 0.0]])
    assert validation.relative_l2(values, reference, [1.0, 3.0]) == pytest.approx(0.1)


def test_relative_l2_of_a_black_reference_is_nan():
    assert np.isnan(validation.relative_l2(np.ones((2, 3)), np.zeros((2, 3)), [1.0, 1.0]))


def test_face_power_ratios_sum_rgb_and_weights_per_face():
    # Face 4: points of weight 1 and 1, reference sums 3 and 3 -> power 6; HiRad 3.3 and 3
    # -> 6.3: ratio 1.05. Face 7: weight 2, reference sum 6 -> power 12, HiRad 5.4 -> 10.8:
    # ratio 0.9. Shares 6 / 18 and 12 / 18.
    reference = np.ones((3, 3)) * np.array([[1.0], [1.0], [2.0]])
    values = reference * np.array([[1.1], [1.0], [0.9]])
    ratios = validation.face_power_ratios(values, reference, [1.0, 1.0, 2.0], [4, 4, 7])
    assert ratios[4] == pytest.approx((1.05, 1 / 3))
    assert ratios[7] == pytest.approx((0.9, 2 / 3))


def test_compare_leaves_the_band_out_and_names_the_worst_face():
    # As above plus a third face (id 9) of one point in the band, 10x too bright: it counts
    # neither in the L2 nor among the faces. Worst face 7 (0.9). The L2 over the rest: num =
    # 3 * 0.01 + 0 + 2 * 3 * 0.04 = 0.27, den = 3 + 3 + 2 * 12 = 30 -> sqrt(0.009).
    reference = np.ones((4, 3)) * np.array([[1.0], [1.0], [2.0], [1.0]])
    values = reference * np.array([[1.1], [1.0], [0.9], [10.0]])
    result = validation.compare(values, reference, [1.0, 1.0, 2.0, 5.0], [4, 4, 7, 9],
                                band=[False, False, False, True])
    assert result.rel_l2 == pytest.approx(np.sqrt(0.009))
    assert result.worst_face == 7 and result.worst_ratio == pytest.approx(0.9)
    assert 9 not in result.ratios
    # Total power: (6.3 + 10.8) / 18 = 0.95.
    assert result.power == pytest.approx(0.95)
    # A face under min_share is not a candidate for the worst: face 4 holds 1/3.
    assert validation.compare(values, reference, [1.0, 1.0, 2.0, 5.0], [4, 4, 7, 9],
                              band=[False, False, False, True], min_share=0.5).worst_face == 7
    assert validation.compare(values, reference, [1.0, 1.0, 2.0, 5.0], [4, 4, 7, 9],
                              band=[False, False, False, True], min_share=0.7).worst_face == -1


def unit_square_scene(emission=(0.0, 0.0, 0.0)):
    """One exported face: the unit square in z = 0, counter-clockwise seen from +z."""
    return types.SimpleNamespace(
        vertices=np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]),
        face_indices=np.arange(4), face_sizes=np.array([4]),
        corner_offsets=np.array([0, 4]), emission=np.array([emission], float))


def test_polygon_light_emits_inside_its_polygon_only():
    scene = unit_square_scene()
    light = DesiredLight(0, "polygon", [2.0, 1.0, 0.5],
                         polygon=[[0.2, 0.2, 0], [0.6, 0.2, 0], [0.6, 0.5, 0], [0.2, 0.5, 0]])
    points = np.array([[0.4, 0.3, 0], [0.7, 0.3, 0], [0.4, 0.6, 0]])
    emission = validation.light_emission_at([light], scene, [0, 0, 0], points)
    np.testing.assert_allclose(emission, [[2.0, 1.0, 0.5], [0, 0, 0], [0, 0, 0]])


def test_mask_light_takes_the_texel_under_the_point():
    # A 2 x 4 mask (rows v, columns u) over the square with UV = (x, y): the point
    # (0.6, 0.8) is in column floor(0.6 * 4) = 2, row floor(0.8 * 2) = 1.
    scene = unit_square_scene()
    mask = np.array([[0.0, 0.1, 0.2, 0.3], [0.4, 0.5, 0.6, 0.7]])
    light = DesiredLight(0, "mask", [1.0, 2.0, 3.0], mask=mask,
                         uvs=[[0, 0], [1, 0], [1, 1], [0, 1]])
    emission = validation.light_emission_at([light], scene, [0, 0], [[0.6, 0.8, 0],
                                                                      [0.1, 0.1, 0]])
    np.testing.assert_allclose(emission, [[0.6, 1.2, 1.8], [0, 0, 0]])


def test_the_direct_sun_is_not_emission():
    scene = unit_square_scene()
    sun = DesiredLight(0, "mask", [1.0, 1.0, 1.0], mask=np.ones((1, 1)),
                       uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], source="sun")
    at = np.array([[0.5, 0.5, 0.0]])
    np.testing.assert_allclose(validation.light_emission_at([sun], scene, [0], at), 0.0)
    np.testing.assert_allclose(validation.light_emission_at([sun], scene, [0], at, sun=True),
                               [[1.0, 1.0, 1.0]])


def test_edge_band_is_within_three_centimetres_of_an_emitter_edge():
    # An emitting unit square: its edges are at x, y = 0 and 1. Points 2 cm and 4 cm in.
    scene = unit_square_scene(emission=(1.0, 1.0, 1.0))
    points = np.array([[0.02, 0.5, 0], [0.04, 0.5, 0], [0.5, 0.5, 0], [0.5, 0.975, 0]])
    band = validation.edge_band(scene, [], [0, 0, 0, 0], points)
    assert band.tolist() == [True, False, False, True]


def test_edge_band_covers_a_stencil_and_its_rim_and_a_masks_border():
    scene = unit_square_scene()
    stencil = DesiredLight(0, "polygon", [1.0, 1.0, 1.0], source="stencil",
                           polygon=[[0.2, 0.2, 0], [0.4, 0.2, 0], [0.4, 0.4, 0], [0.2, 0.4, 0]])
    # Inside, 2 cm outside its edge, 10 cm outside.
    points = np.array([[0.3, 0.3, 0], [0.42, 0.3, 0], [0.5, 0.3, 0]])
    assert validation.edge_band(scene, [stencil], [0, 0, 0], points).tolist() == \
        [True, True, False]
    # A mask lit in its right half (u >= 0.5) of 100 texels a side (1 cm): the border texels'
    # centres are at x = 0.505 (and along the square's own edges x = 0.995, y = 0.005, 0.995).
    # x = 0.45 is 5.5 cm from 0.505 (out of a band 3 cm + a texel), x = 0.48 is 2.5 cm (in),
    # x = 0.75 is 24 cm (out).
    mask = np.zeros((100, 100))
    mask[:, 50:] = 1.0
    light = DesiredLight(0, "mask", [1.0, 1.0, 1.0], mask=mask,
                         uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], source="texture")
    points = np.array([[0.45, 0.5, 0], [0.48, 0.5, 0], [0.75, 0.5, 0]])
    assert validation.edge_band(scene, [light], [0, 0, 0], points).tolist() == \
        [False, True, False]


def test_edge_band_covers_the_direct_suns_patch_border():
    # The direct sun jumps at its patch's edge as an emitter's emission does: a sun mask lit
    # in its right half makes the same band as a painted mask (x = 0.48 in, 0.45 and 0.75 out).
    scene = unit_square_scene()
    mask = np.zeros((100, 100))
    mask[:, 50:] = 1.0
    sun = DesiredLight(0, "mask", [1.0, 1.0, 1.0], mask=mask,
                       uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], source="sun")
    points = np.array([[0.45, 0.5, 0], [0.48, 0.5, 0], [0.75, 0.5, 0]])
    assert validation.edge_band(scene, [sun], [0, 0, 0], points).tolist() == \
        [False, True, False]
