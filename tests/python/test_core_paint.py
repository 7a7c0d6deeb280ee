"""addon/core/paint.py: vertex and texture paint -> mask lights, checked on the real solver.

Numbers come from theory: the integral of a linear function over a triangle is its area x the
mean of its corner values, so a face's painted power is known exactly; mask lights integrate
their mask exactly (README: summed-area table and exact pixel clipping), so the solver's leaf
emissions x areas must add up to it, to float32 mask precision.
"""

import numpy as np
import pytest

import _hirad
from core.paint import (cell_averages, decompose_colors, texture_paint_lights,
                        vertex_paint_lights)
from test_core_lights import leaf_power, rel_max, room, solved

E = np.array([3.0, 2.0, 1.0])
# float32 masks: each value is rounded to 2^-24 relative.
MASK_RTOL = 1e-6


def painted(faces, corner_colors):
    """(L, 3) loop colors: corner_colors {face index: (n, 3)}, others black."""
    colors = np.zeros((len(faces.positions), 3))
    for f, c in corner_colors.items():
        colors[faces.corner_range(f)] = c
    return colors


def analytic_power(faces, f, corner_values, tris=None):
    """(3,) exact integral of the fan-interpolated corner values over face f (scene units^2
    x value): sum over triangles of area x mean corner value."""
    q = faces.to_plane(f, faces.corners(f))
    tris = faces.triangles(f) if tris is None else tris
    total = np.zeros(3)
    for t in tris:
        a, b, c = q[t]
        area = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        total += area * corner_values[t].mean(axis=0)
    return total


# --- vertex paint -----------------------------------------------------------------------


def test_uniform_paint_equals_emitting_face():
    """Paint of one color on a whole face = the face emitting that radiance. The 1 x 1 mask
    by naive differs from the emitting scene only by the mask face's finer elements (naive
    refines a mask face to the finest size); the bound is the solver's own convergence
    tolerance (1e-4, the largest change relative to the largest radiosity). Measured 4.1e-5
    for the mask and 2.2e-5 for a polygon light equal to the face (naive cuts it into two
    triangles; 1.5e-4 before the transport correction weighted coarse sources by the kernel,
    which is why uniform paint became a 1 x 1 mask, still the simpler light)."""
    ref = solved(room(emit={("back", 3): E}).scene).face_radiosity()
    b = room()
    faces = b.faces("back")
    lights = vertex_paint_lights(faces, painted(faces, {3: np.tile(E, (4, 1))}))
    assert len(lights) == 1 and lights[0].mask.shape == (1, 1)
    np.testing.assert_array_equal(lights[0].emission, E)
    s = b.scene
    mask_solver = _hirad.Solver(s)
    lights[0].add_to(mask_solver, "naive")
    poly_solver = _hirad.Solver(s)
    poly_solver.add_light(int(faces.face_ids[3]), faces.corners(3), E, method="naive")
    err_mask = rel_max(mask_solver.face_radiosity(), ref)
    err_poly = rel_max(poly_solver.face_radiosity(), ref)
    print("uniform paint vs emitting face: 1x1 mask", err_mask, "whole-face polygon", err_poly)
    assert err_mask < 1e-4
    assert err_poly < 1e-4


def test_fade_across_quad_emits_half_the_power():
    """Two corners lit, two dark: a linear fade, power E x strength x area / 2 (theory), and
    its centre of power one third of the way from the lit edge (first moment of 1 - y/h)."""
    b = room()
    faces = b.faces("back")
    f = 0  # corners (0,0,0) (0.5,0,0) (0.5,0.5,0) (0,0.5,0): lit along y = 0
    strength = 2.0
    lights = vertex_paint_lights(faces, painted(faces, {f: [E, E, 0 * E, 0 * E]}), strength)
    assert len(lights) == 1  # one color: one light
    fid = int(faces.face_ids[f])
    expected = E * strength * faces.area[f] / 2
    s = solved(b.scene)
    for method in ("fe", "ar"):
        lid = lights[0].add_to(s, method)
        power, centroid, leaf = leaf_power(s, fid)
        np.testing.assert_allclose(power, expected, rtol=MASK_RTOL)
        y_mean = (leaf[:, 0] * centroid[:, 1]).sum() / leaf[:, 0].sum()
        # Analytic: h/3 with h = 0.5; the mask is piecewise constant on 1/32 of the fade.
        assert abs(y_mean - 0.5 / 3) < 0.5 / 32
        s.remove_light(lid, method=method)
    lights[0].add_to(s, "naive")
    np.testing.assert_allclose(leaf_power(s, fid)[0], expected, rtol=MASK_RTOL)


def test_two_colors_decompose_exactly_per_channel():
    """Corner colors of different hues: one light per channel, and each channel's power is
    the analytic integral, on a quad and on a concave hexagon (ear-clipped, or interpolated
    over caller-given triangles as Blender's loop_triangles would give)."""
    b = room()
    # A concave L-shaped hexagon floating in the room, lit side +z.
    ell = np.array([[0.2, 0.2, 0.5], [0.6, 0.2, 0.5], [0.6, 0.4, 0.5], [0.4, 0.4, 0.5],
                    [0.4, 0.6, 0.5], [0.2, 0.6, 0.5]])
    b.add("ell", ell, [6], np.arange(6), 0.5)
    back, hexagon = b.faces("back"), b.faces("ell")
    quad_colors = np.array([[1.0, 0.5, 0], [0, 0, 1], [0.2, 0.2, 0.2], [0.7, 0, 0.3]])
    hex_colors = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]])
    strength = 1.5
    given = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])  # a fan, valid for this L
    cases = [(back, 2, quad_colors, {}, None),
             (hexagon, 0, hex_colors, {}, None),
             (hexagon, 0, hex_colors,
              dict(loop_triangles=given, loop_triangle_faces=np.zeros(4, int)), given)]
    s = solved(b.scene)
    for faces, f, colors, kw, tris in cases:
        lights = vertex_paint_lights(faces, painted(faces, {f: colors}), strength, **kw)
        assert len(lights) == 3
        assert [np.flatnonzero(l.emission).tolist() for l in lights] == [[0], [1], [2]]
        ids = [l.add_to(s, "fe") for l in lights]
        power = leaf_power(s, int(faces.face_ids[f]))[0]
        expected = strength * analytic_power(faces, f, colors, tris)
        print("per-channel power", power, "analytic", expected)
        np.testing.assert_allclose(power, expected, rtol=MASK_RTOL)
        for lid in ids:
            s.remove_light(lid, method="fe")
    # The two triangulations of the L interpolate differently: the test tells them apart.
    assert not np.allclose(analytic_power(hexagon, 0, hex_colors),
                           analytic_power(hexagon, 0, hex_colors, given))


def test_rank_one_paint_is_one_light():
    b = room()
    faces = b.faces("back")
    hue = np.array([1.0, 0.5, 0.25])
    scale = np.array([1.0, 0.6, 0.1, 0.3])
    lights = vertex_paint_lights(faces, painted(faces, {1: scale[:, None] * hue}))
    assert len(lights) == 1
    np.testing.assert_allclose(lights[0].emission / lights[0].emission.max(), hue, rtol=1e-12)
    s = solved(b.scene)
    lights[0].add_to(s, "fe")
    expected = analytic_power(faces, 1, scale[:, None] * hue)
    np.testing.assert_allclose(leaf_power(s, int(faces.face_ids[1]))[0], expected,
                               rtol=MASK_RTOL)


def test_decompose_colors_reconstructs():
    rng = np.random.default_rng(3)
    colors = rng.random((50, 3))
    for c in (colors, colors[:, :1] * [0.2, 0.4, 0.8]):
        parts = decompose_colors(c)
        back = sum(cov[:, None] * e for e, cov in parts)
        np.testing.assert_allclose(back, c, atol=1e-12)
        assert all(cov.min() >= 0 and cov.max() <= 1 for _, cov in parts)
    assert len(decompose_colors(colors[:, :1] * [0.2, 0.4, 0.8])) == 1
    assert decompose_colors(np.zeros((4, 3))) == []


def test_cell_averages_are_exact_means():
    # f = x / 3 on the rectangle [0, 3] x [0, 2] (two fan triangles), 3 x 2 texels: each
    # texel's mean is f at its centre.
    tri = np.array([[[0.0, 0], [3, 0], [3, 2]], [[0, 0], [3, 2], [0, 2]]])
    m = cell_averages(tri, tri[..., 0] / 3, 2, 3)
    np.testing.assert_allclose(m, np.tile([0.5, 1.5, 2.5], (2, 1)) / 3, atol=1e-15)
    # The lower triangle alone (y <= 2x/3): texel [0, 1] x [0, 1] holds the triangle
    # (0,0) (1,0) (1,2/3), centroid x = 2/3, so its mean of x / 3 is 2/9; texel
    # [0, 1] x [1, 2] lies outside (0).
    one = cell_averages(tri[:1], tri[:1, :, 0] / 3, 2, 3)
    assert abs(one[0, 0] - 2 / 9) < 1e-15 and one[1, 0] == 0


def test_unpainted_faces_give_no_light_and_bad_input():
    b = room()
    faces = b.faces("back")
    assert vertex_paint_lights(faces, np.zeros((16, 3))) == []
    colors = painted(faces, {2: np.tile(E, (4, 1))})
    assert vertex_paint_lights(faces, colors, 0.0) == []
    assert [l.face for l in vertex_paint_lights(faces, colors)] == [int(faces.face_ids[2])]
    colors[5, 1] = np.nan
    with pytest.raises(ValueError, match="loop 5 .*face 1"):
        vertex_paint_lights(faces, colors)
    with pytest.raises(ValueError, match="colors must have shape"):
        vertex_paint_lights(faces, np.zeros((15, 3)))
    with pytest.raises(ValueError, match="strength of face 1"):
        vertex_paint_lights(faces, np.zeros((16, 3)), [1.0, -1.0, 1.0, 1.0])


# --- texture paint ----------------------------------------------------------------------


def wall_uvs(faces, lo=0.0, hi=1.0):
    """(L, 2) UVs of the back wall (z = 0, x, y in [0, 1]) mapped onto [lo, hi]^2."""
    p = faces.positions
    return lo + (hi - lo) * p[:, :2]


def blobs(n=64):
    """(n, n, 4) image: a soft red disc in the lower-left quarter spilling right, a blue
    square in the upper-left quarter, a green ramp in the top-right corner up to the image's
    border; alpha 1 (ignored)."""
    c = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(c, c)  # u along columns, v along rows (row 0 = v = 0)
    img = np.zeros((n, n, 4))
    img[..., 0] = 2.0 * np.clip(1 - np.hypot(u - 0.4, v - 0.25) / 0.2, 0, 1)
    img[..., 2] = 0.5 * ((u > 0.1) & (u < 0.3) & (v > 0.6) & (v < 0.9))
    img[..., 1] = np.where((u > 0.85) & (v > 0.8), u + v - 1.6, 0.0)
    img[..., 3] = 1.0
    return img


def full_image_light(light, image, uvs_full, strength):
    """The same light as a mask over the whole image with the face's original UVs."""
    e = light.emission
    mask = np.clip(image[..., :3] @ e * strength / (e @ e), 0, 1)
    return mask, uvs_full


@pytest.mark.parametrize("lo, hi", [(0.0, 1.0), (0.2, 1.3)])
def test_texture_crop_equals_uncropped_mask(lo, hi):
    """Cropping the image to the face and remapping its UVs changes no integral: the same
    solution as the whole image as mask (FE, and naive for the second case; 1e-6 relative).
    With [0.2, 1.3] the top-right quad's UVs run off the image, into the solver's border
    texels, where the green ramp reaches the image's edge."""
    b = room()
    faces = b.faces("back")
    image, strength = blobs(), 1.5
    uvs = wall_uvs(faces, lo, hi)
    lights = texture_paint_lights(faces, image, uvs, strength)
    painted_faces = sorted({l.face for l in lights})
    assert len(painted_faces) >= 2
    assert max(l.mask.size for l in lights) < image.shape[0] * image.shape[1] / 2  # cropped
    for method in ("fe", "naive") if hi > 1 else ("fe",):
        a = _hirad.Solver(b.scene) if method == "naive" else solved(b.scene)
        c = _hirad.Solver(b.scene) if method == "naive" else solved(b.scene)
        for light in lights:
            light.add_to(a, method)
            f = int(np.flatnonzero(faces.face_ids == light.face)[0])
            mask, face_uvs = full_image_light(light, image, uvs[faces.corner_loops[
                faces.corner_range(f)]], strength)
            c.add_mask_light(light.face, mask, face_uvs, light.emission, method=method)
        err = rel_max(a.face_radiosity(), c.face_radiosity())
        print(method, lo, hi, "cropped vs whole-image mask", err, len(lights), "lights")
        assert err < 1e-6


def test_texture_power_is_the_image_integral():
    """Each back-wall quad maps to a 32 x 32 quarter of a 64 x 64 image, so a texel is
    0.25 / 1024 m^2 of wall: power = strength x sum of texels x that (theory)."""
    b = room()
    faces = b.faces("back")
    image, strength = blobs(), 1.5
    lights = texture_paint_lights(faces, image, wall_uvs(faces), strength)
    s = solved(b.scene)
    for light in lights:
        light.add_to(s, "fe")
    for f in range(4):
        x0, y0 = faces.corners(f)[:, :2].min(axis=0)
        j, i = int(round(x0 * 64)), int(round(y0 * 64))
        expected = strength * image[i:i + 32, j:j + 32, :3].sum(axis=(0, 1)) * 0.25 / 1024
        got = leaf_power(s, int(faces.face_ids[f]))[0]
        np.testing.assert_allclose(got, expected, rtol=MASK_RTOL, atol=1e-12)
    # Quads (builders.quad_grid order): 0 lower left, 1 upper left, 2 lower right, 3 upper
    # right. Faces 0 and 2 hold the red disc (red only: one light each), face 1 the blue
    # square, face 3 the green ramp.
    by_face = {}
    for light in lights:
        by_face.setdefault(light.face, []).append(np.flatnonzero(light.emission).tolist())
    ids = faces.face_ids
    assert by_face == {ids[0]: [[0]], ids[1]: [[2]], ids[2]: [[0]], ids[3]: [[1]]}


def test_texture_whole_face_uniform_is_one_texel_and_no_paint_no_light():
    b = room()
    faces = b.faces("back")
    image = np.zeros((8, 8, 3))
    assert texture_paint_lights(faces, image, wall_uvs(faces)) == []
    image[:4, :4] = [0.3, 0.2, 0.1]  # exactly face 0's quarter
    lights = texture_paint_lights(faces, image, wall_uvs(faces), 2.0)
    # Face 0 is uniform: a 1 x 1 mask. Faces 1, 2 and 3 touch the painted texels only along
    # their edges (zero area), so they get nothing: a light there would cover nothing.
    assert [(l.face, l.mask.shape) for l in lights] == [(faces.face_ids[0], (1, 1))]
    np.testing.assert_allclose(lights[0].emission, [0.6, 0.4, 0.2])


def test_texture_bad_input():
    b = room()
    faces = b.faces("back")
    image = np.zeros((8, 8, 3))
    image[3, 5, 1] = -1.0
    with pytest.raises(ValueError, match="row 3, column 5"):
        texture_paint_lights(faces, image, wall_uvs(faces))
    with pytest.raises(ValueError, match="image must have shape"):
        texture_paint_lights(faces, np.zeros((8, 8)), wall_uvs(faces))
    with pytest.raises(ValueError, match="uvs must have shape"):
        texture_paint_lights(faces, np.zeros((8, 8, 3)), wall_uvs(faces)[:3])
