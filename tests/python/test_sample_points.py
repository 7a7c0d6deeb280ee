"""solver.sample_points: prepared samples, the final gather kept current by a sparse product.

The reference is always a fresh gather of the same points (radiosity_at, gather=True) after
the same updates. Where no shadow rays are cast (visibility_rays 0), the two differ only by
the near clusters' expansion budget (1e-4 of the irradiance); with rays, also by the
visibility of kept links whose sources' light changed by the bounces alone (their rays go
where the light was). The direct-light figures are checked against Lambert's formula
(builders.lambert_ff).
"""

import numpy as np
import pytest

import _hirad
import builders
from conftest import small_room


def rel_l2(a, b):
    return float(np.sqrt(((a - b) ** 2).sum() / (b ** 2).sum()))


def leaf_points(solver, count, seed=1):
    """(faces, points): `count` leaf centroids drawn at random."""
    el = solver.elements()
    pick = np.random.default_rng(seed).choice(np.flatnonzero(el["leaf"]), count)
    return el["face"][pick], el["centroid"][pick]


BACK = 4  # small_room's z = 0 wall, facing +z
QUAD = np.array([(0.6, 0.3, 0), (0.9, 0.3, 0), (0.85, 0.7, 0), (0.6, 0.75, 0)])
LEFT = 2  # the x = 0 wall
TRIANGLE = np.array([(0, 0.3, 0.3), (0, 0.6, 0.3), (0, 0.6, 0.7)])


@pytest.fixture(params=[0, 16], ids=["no-rays", "16-rays"])
def rays(request):
    return request.param


def test_prepared_equals_the_fresh_gather(rays):
    s = builders.solve(small_room(), visibility_rays=rays)
    s.add_light(BACK, QUAD, (3, 3, 3), "fe")  # a light known to the samples: exact coverage
    faces, points = leaf_points(s, 1500)
    pts = s.sample_points(faces, points)
    assert len(pts) == 1500
    fresh = s.radiosity_at(faces, points, gather=True)
    # Float weights and radiosities: the same sum to 1e-5.
    np.testing.assert_allclose(pts.radiance(), fresh, rtol=1e-5, atol=1e-8 * fresh.max())
    stats = pts.stats()
    assert stats["samples"] == 1500 and stats["regathered"] == 1500
    assert stats["terms"] >= stats["links"] > 0
    assert stats["bytes"] >= 8 * stats["terms"] + 20 * stats["links"]


@pytest.mark.parametrize("method", ["fe", "ar"])
def test_emission_change_of_a_known_light_is_a_sparse_product(method, rays):
    # Without a new light, nothing but the radiosities and the light's emission change:
    # no link is gathered again (FE; AR changes no mesh for a light it refined already).
    s = builders.solve(small_room(), visibility_rays=rays)
    light = s.add_light(BACK, QUAD, (3, 3, 3), method)
    faces, points = leaf_points(s, 1500)
    pts = s.sample_points(faces, points)
    s.set_light_emission(light, (8, 2, 1), method)
    got = pts.radiance()
    fresh = s.radiosity_at(faces, points, gather=True)
    stats = pts.stats()
    assert stats["regathered"] == 0
    if method == "fe":
        assert stats["relinked"] == 0 and stats["links_gathered"] == 0
    # Measured (no rays / 16 rays): FE 2e-6 / 8e-4, AR 2e-6 / 6e-4.
    assert rel_l2(got, fresh) < (1e-4 if rays == 0 else 3e-3)


@pytest.mark.parametrize("method", ["fe", "ar"])
def test_a_new_light_reaches_the_samples(method, rays):
    s = builders.solve(small_room(), visibility_rays=rays)
    faces, points = leaf_points(s, 1500)
    pts = s.sample_points(faces, points)
    before = pts.radiance()
    s.add_light(BACK, QUAD, (3, 3, 3), method)
    s.add_light(LEFT, TRIANGLE, (2, 4, 2), method)
    got = pts.radiance()
    fresh = s.radiosity_at(faces, points, gather=True)
    stats = pts.stats()
    # The links to the lit walls' elements are gathered again (AR's new links too), the
    # others keep their weights: the samples follow the fresh gather (measured, no rays /
    # 16 rays: FE 2e-6 / 1e-3, AR 2e-6 / 1.6e-3) ...
    assert stats["relinked"] > 0 and stats["links_gathered"] > 0
    assert stats["links_gathered"] < 0.5 * stats["links"]
    assert rel_l2(fresh, before) > 0.05
    assert rel_l2(got, fresh) < (1e-4 if rays == 0 else 5e-3)
    # ... and a regather gives the fresh gather again.
    pts.regather()
    np.testing.assert_allclose(pts.radiance(), fresh, rtol=1e-5, atol=1e-8 * fresh.max())


def test_removed_light_and_edit_batches(rays):
    s = builders.solve(small_room(), visibility_rays=rays)
    a = s.add_light(BACK, QUAD, (3, 3, 3), "fe")
    faces, points = leaf_points(s, 1000)
    pts = s.sample_points(faces, points)
    s.remove_light(a, "fe")
    assert rel_l2(pts.radiance(), s.radiosity_at(faces, points)) < (1e-4 if rays == 0 else 3e-3)
    s.edit_lights(add=[{"face": LEFT, "polygon": TRIANGLE, "emission": (1, 2, 3)}], method="ar")
    assert rel_l2(pts.radiance(), s.radiosity_at(faces, points)) < 0.01


def disc_mask(cx, cy, radius, size=64):
    """A (size, size) mask: 1 inside the disc (pixel units), 0 outside."""
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    return (((xx - cx) ** 2 + (yy - cy) ** 2) < radius ** 2).astype(np.float32)


BACK_UVS = np.array([(0.0, 0), (1, 0), (1, 1), (0, 1)])  # the back wall's corners' UVs


@pytest.mark.parametrize("method", ["fe", "ar", "naive"])
def test_prepared_follows_light_edits_as_a_fresh_gather(method, rays):
    # Polygon and mask lights added, edited (remove + add, a new id each time) and removed
    # on the back wall and the left wall: after each update the prepared samples follow a
    # fresh gather of the same points (the links to a face with a new light gathered again,
    # the others kept, their rays where the light was when they were cast). Measured, no
    # rays / 16 rays: at most 1e-7 / 2.3e-3 (FE), 1e-7 / 1.3e-3 (AR), 1e-7 / 8e-8 (naive,
    # which gathers every sample again).
    s = builders.solve(small_room(), visibility_rays=rays)
    faces, points = leaf_points(s, 1000)
    pts = s.sample_points(faces, points)
    errors = []

    def check():
        got = pts.radiance()
        fresh = s.radiosity_at(faces, points, gather=True)
        errors.append(rel_l2(got, fresh))

    quad = s.add_light(BACK, QUAD, (3, 3, 3), method)
    check()
    mask = s.add_mask_light(BACK, disc_mask(20, 40, 12), BACK_UVS, (2, 1, 2), method=method)
    check()
    [quad] = s.edit_lights(add=[{"face": BACK, "polygon": QUAD - (0.3, 0.1, 0),
                                 "emission": (3, 3, 3)}], remove=[quad], method=method)
    check()
    [mask] = s.edit_lights(add=[{"face": BACK, "mask": disc_mask(24, 36, 14), "uvs": BACK_UVS,
                                 "emission": (2, 1, 2)}], remove=[mask], method=method)
    check()
    s.add_light(LEFT, TRIANGLE, (2, 4, 2), method)
    check()
    s.remove_light(quad, method)
    check()
    s.remove_light(mask, method)
    check()
    assert max(errors) < (1e-4 if rays == 0 else 5e-3)


@pytest.mark.parametrize("method", ["fe", "ar"])
def test_new_light_shapes_without_rays(method, rays):
    # exact_new_lights=False, new_light_shapes=True: a new light reaches each kept link by
    # its exact coverage of the source times the link's visibility as gathered, no new rays.
    # FE without rays: that is the fresh gather itself, where the radiosities alone
    # (new_light_shapes=False) take each light as its mean over the elements it lies on.
    # With rays the visibility kept (cast where the light was not) dominates, and AR's kept
    # links still read the parts of their sources as they were before AR split them: both
    # then stay where the radiosities alone are. Measured on the reflected light, shapes /
    # radiosities alone / a fresh gather's exact_new_lights: FE 3e-7 / 1.2e-2 / 3e-7 without
    # rays, 1.8e-2 / 1.9e-2 / 2.8e-3 with 16; AR 6.2e-3 / 6.1e-3 / 3e-7, 5.2e-3 / 5.2e-3 /
    # 2.6e-3.
    s = builders.solve(small_room(), visibility_rays=rays)
    faces, points = leaf_points(s, 1000)
    shapes = s.sample_points(faces, points, exact_new_lights=False, new_light_shapes=True)
    plain = s.sample_points(faces, points, exact_new_lights=False)
    s.add_light(BACK, QUAD, (3, 3, 3), method)
    s.add_mask_light(LEFT, disc_mask(20, 40, 12), BACK_UVS, (2, 1, 2), method=method)
    emission = s.emission_at(faces, points)
    fresh = s.radiosity_at(faces, points, gather=True) - emission
    error = rel_l2(shapes.radiance() - emission, fresh)
    coarse = rel_l2(plain.radiance() - emission, fresh)
    if method == "fe":  # FE changes no link: nothing is gathered again, no ray cast
        assert shapes.stats()["links_gathered"] == 0
        if rays == 0:
            assert error < 1e-5 and coarse > 5e-3
    assert error < 1.05 * coarse and error < 3e-2


def test_naive_update_regathers_every_sample():
    s = builders.solve(small_room())
    faces, points = leaf_points(s, 800)
    pts = s.sample_points(faces, points)
    s.add_light(BACK, QUAD, (3, 3, 3), "naive")
    got = pts.radiance()
    assert pts.stats()["regathered"] == 800
    fresh = s.radiosity_at(faces, points, gather=True)
    np.testing.assert_allclose(got, fresh, rtol=1e-5, atol=1e-8 * fresh.max())


def test_dark_scene_then_a_light_by_fe():
    # Nothing emits at the solve, so every link brings nothing and casts no rays; once a
    # light is added its links are gathered from the point (visibility included). Direct
    # light at a floor point opposite the light: rho E F by Lambert's formula; the floor
    # sees the light whole (the block stands elsewhere), and the closed room's walls
    # (rho 0.5-0.6) add their bounces: measured 1.24 and 1.29 times the direct light.
    s = builders.solve(small_room(light=0.0))
    centre = np.array([[0.75, 0.0, 0.75], [0.8, 0.0, 0.3]])
    floor = 0  # small_room's first face
    pts = s.sample_points(np.full(2, floor), centre)
    np.testing.assert_array_equal(pts.radiance(), 0.0)
    ceiling_light = np.array([(0.6, 1.0, 0.6), (0.9, 1.0, 0.6), (0.9, 1.0, 0.9), (0.6, 1.0, 0.9)])
    s.add_light(1, ceiling_light, (4, 4, 4), "fe")  # face 1: the ceiling, facing down
    got = pts.radiance()
    fresh = s.radiosity_at(np.full(2, floor), centre, gather=True)
    assert pts.stats()["relinked"] == 2 and pts.stats()["links_gathered"] > 0
    np.testing.assert_allclose(got, fresh, rtol=1e-5)
    direct = 0.5 * 4 * builders.lambert_ff(centre, (0, 1, 0), ceiling_light)
    assert np.all(got[:, 0] >= 0.99 * direct) and np.all(got[:, 0] <= 1.5 * direct)


def test_unchanged_solver_returns_the_same_values_without_work():
    s = builders.solve(small_room())
    faces, points = leaf_points(s, 300)
    pts = s.sample_points(faces, points)
    first = pts.radiance()
    np.testing.assert_array_equal(pts.radiance(), first)
    # A failed update changes nothing.
    with pytest.raises(ValueError):
        s.remove_light(12345, "fe")
    np.testing.assert_array_equal(pts.radiance(), first)


def test_radiosity_at_gathers_by_default():
    s = builders.solve(small_room())
    faces, points = leaf_points(s, 50)
    np.testing.assert_array_equal(s.radiosity_at(faces, points),
                                  s.radiosity_at(faces, points, gather=True))
    light_face = 6  # small_room's light quad, after the six walls: radiance 5
    e = s.emission_at(faces, points)
    np.testing.assert_array_equal(e, np.repeat(np.where(faces == light_face, 5.0, 0.0)[:, None], 3, axis=1))
    np.testing.assert_array_equal(s.emission_at([light_face], [[0.5, 0.999, 0.5]]), [[5, 5, 5]])


def test_bad_queries_raise_value_error():
    s = builders.solve(small_room())
    with pytest.raises(ValueError, match=r"sample_points: points\[1\] is not finite"):
        s.sample_points([0, 0], [[0.5, 0, 0.5], [np.nan, 0, 0]])
    with pytest.raises(ValueError, match=r"sample_points: face_ids\[0\]: face 99"):
        s.sample_points([99], [[0.5, 0, 0.5]])
    with pytest.raises(ValueError, match="emission_at: face_ids"):
        s.emission_at([-1], [[0.5, 0, 0.5]])
    with pytest.raises(RuntimeError, match="solve"):
        _hirad.Solver(small_room()).sample_points([0], [[0.5, 0, 0.5]])
