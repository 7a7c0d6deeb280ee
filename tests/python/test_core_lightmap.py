"""Lightmap baking core (addon/core/lightmap.py): rasterisation, sampling, dilation, sRGB.

References: naive per-texel loops and Sutherland-Hodgman clipping written here, the
solver's own radiosity_at, and the IEC 61966-2-1 sRGB curve.
"""

import os

import numpy as np
import pytest

import _hirad
import builders
from core import lightmap

SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")
CORNELL = os.path.join(SCENES_DIR, "cornell_box.obj")


# ---------------------------------------------------------------------------------------
# Helpers and naive references


def texel_centres(width, height):
    """(H*W, 2) centres in texel units, flat index r * W + c."""
    r, c = np.divmod(np.arange(width * height), width)
    return np.column_stack([c + 0.5, r + 0.5])


def segment_distance(p, a, b):
    """Distances (K,) of points p (K, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def naive_inside_and_distance(p, tri):
    """Float test of points p (K, 2) against one triangle tri (3, 2) (either winding):
    inside (K,) bool and the distance (K,) to the triangle's boundary."""
    e, d = [], []
    for k in range(3):
        a, b = tri[k], tri[(k + 1) % 3]
        ab = b - a
        e.append(ab[0] * (p[:, 1] - a[1]) - ab[1] * (p[:, 0] - a[0]))
        d.append(segment_distance(p, a, b))
    e = np.array(e)
    inside = (e >= 0).all(axis=0) | (e <= 0).all(axis=0)
    return inside, np.min(d, axis=0)


def clip_area(poly, x0, x1, y0, y1):
    """Area of polygon poly (n, 2) clipped to the rectangle [x0, x1] x [y0, y1]
    (Sutherland & Hodgman 1974)."""
    pts = [np.asarray(p, float) for p in poly]
    for axis, bound, keep_less in ((0, x1, True), (0, x0, False), (1, y1, True), (1, y0, False)):
        out = []
        for k in range(len(pts)):
            a, b = pts[k], pts[(k + 1) % len(pts)]
            ina = a[axis] <= bound if keep_less else a[axis] >= bound
            inb = b[axis] <= bound if keep_less else b[axis] >= bound
            if ina:
                out.append(a)
            if ina != inb:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + t * (b - a))
        pts = out
        if not pts:
            return 0.0
    x, y = np.array(pts).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def naive_dilate(image, mask, passes):
    """Per-texel loop reference for lightmap.dilate."""
    img = image.astype(np.float64).copy()
    mask = mask.copy()
    h, w = mask.shape
    for _ in range(passes):
        new_img, new_mask = img.copy(), mask.copy()
        for r in range(h):
            for c in range(w):
                if mask[r, c]:
                    continue
                vals = [img[rr, cc] for rr in range(max(r - 1, 0), min(r + 2, h))
                        for cc in range(max(c - 1, 0), min(c + 2, w)) if mask[rr, cc]]
                if vals:
                    new_img[r, c] = np.mean(vals, axis=0)
                    new_mask[r, c] = True
        img, mask = new_img, new_mask
    return img, mask


def bilinear(image, uv):
    """GL-style bilinear lookup (texel centres at (c + 0.5) / W, clamp to edge) of an
    (H, W, 3) image at uv (K, 2), row 0 = v 0."""
    h, w = image.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    c0, r0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - c0)[:, None], (y - r0)[:, None]

    def at(r, c):
        return image[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)].astype(np.float64)

    return ((1 - fx) * (1 - fy) * at(r0, c0) + fx * (1 - fy) * at(r0, c0 + 1)
            + (1 - fx) * fy * at(r0 + 1, c0) + fx * fy * at(r0 + 1, c0 + 1))


def world_barycentric(p, tri):
    """Barycentric coordinates (K, 3) of points p (K, 3) projected into triangles tri
    (K, 3, 3), and their distances to the triangles' planes (K,)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = p - tri[:, 0]
    plane = np.abs(np.einsum("kc,kc->k", d, n))
    g = np.stack([np.stack([np.einsum("kc,kc->k", e1, e1), np.einsum("kc,kc->k", e1, e2)], -1),
                  np.stack([np.einsum("kc,kc->k", e2, e1), np.einsum("kc,kc->k", e2, e2)], -1)],
                 -2)
    rhs = np.stack([np.einsum("kc,kc->k", d, e1), np.einsum("kc,kc->k", d, e2)], -1)
    l12 = np.linalg.solve(g, rhs[..., None])[..., 0]
    return np.column_stack([1 - l12.sum(axis=1), l12]), plane


@pytest.fixture(scope="module")
def cornell():
    scene, info = _hirad.load_obj(CORNELL)
    solver = _hirad.Solver(scene, bf_epsilon=3e-3)
    solver.solve()
    quads = builders.obj_quads(CORNELL)
    assert len(quads) == info["faces"] == scene.num_faces and info["mesh_names"][2] == "light"
    return scene, solver, quads


def lit_box():
    """A closed unit box of quads (reflectance 0.5), 3 x 3 quads per wall, with a 0.3 x 0.3
    light (radiance 5) just under the ceiling, facing down. Returns scene, walls (as
    builders.unit_cube_inward), light mesh."""
    scene = _hirad.Scene()
    walls = builders.unit_cube_inward(scene, 0.5, n=3)
    light = builders.add_rect(scene, (0.35, 0.999, 0.35), (0.3, 0, 0), (0, 0, 0.3), 0.0, 5.0)
    return scene, walls, light


@pytest.fixture(scope="module")
def box():
    scene, walls, light = lit_box()
    return scene, walls, light, builders.solve(scene, bf_epsilon=1e-3)


def rect_quads(origin, u, v, n):
    """(n*n, 4, 3) corners of builders.add_rect(..., nu=nv=n)'s quads, in its face order."""
    verts, _, idx = builders.quad_grid(origin, u, v, n, n)
    return verts[idx.reshape(-1, 4)]


# ---------------------------------------------------------------------------------------
# Rasterisation


def random_triangles(rng, count, width, height):
    """Triangles in texel units inside the map: sizes from 0.3 to 20 texels, some slivers."""
    tris = []
    for k in range(count):
        centre = rng.uniform([4, 4], [width - 4, height - 4])
        size = np.exp(rng.uniform(np.log(0.3), np.log(20.0)))
        t = centre + rng.normal(0, size, (3, 2))
        if k % 5 == 0:  # a sliver: third corner near the first edge's midpoint
            t[2] = 0.5 * (t[0] + t[1]) + rng.normal(0, 0.05, 2)
        tris.append(np.clip(t, 0.5, [width - 0.5, height - 0.5]))
    return np.array(tris)


def lift(tri_px):
    """World corners (T, 3, 3) for triangles in texel units: (x, y, 0.3 x - 0.2 y), so the
    world x, y of a sample are its UV in texel units."""
    x, y = tri_px[..., 0], tri_px[..., 1]
    return np.stack([x, y, 0.3 * x - 0.2 * y], axis=-1)


def test_texel_count_and_positions_against_naive():
    width, height = 61, 47
    rng = np.random.default_rng(3)
    centres = texel_centres(width, height)
    scale = np.array([width, height])
    for tri in random_triangles(rng, 40, width, height):
        uv, world = (tri / scale)[None], lift(tri[None])
        uv0, world0 = uv.copy(), world.copy()
        s = lightmap.texel_samples(uv, world, [7], width, height)
        # Inputs stay as given (about half the triangles are clockwise and get reordered).
        np.testing.assert_array_equal(uv, uv0)
        np.testing.assert_array_equal(world, world0)
        assert s.texel.dtype == np.int64 and s.point.shape == (len(s.texel), 3)
        assert np.all(s.face_id == 7) and np.all(s.triangle == 0) and s.overlapping == 0
        centre_set = s.texel[~s.conservative]
        # Count of centres inside = UV area x W x H within the boundary term.
        e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
        area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
        perimeter = sum(np.linalg.norm(tri[k] - tri[k - 1]) for k in range(3))
        assert abs(len(centre_set) - area) <= perimeter + 1
        # Same set as a float test of every centre, away from the snapping band.
        inside, dist = naive_inside_and_distance(centres, tri)
        clear = dist > 0.01
        got = np.zeros(width * height, bool)
        got[centre_set] = True
        np.testing.assert_array_equal(got[clear], inside[clear])
        # Centre samples are the texel centres' images (world x, y = texel coordinates).
        xy = s.point[:, :2]
        off = np.linalg.norm(xy - centres[s.texel], axis=1)
        exact = ~s.conservative & clear[s.texel]
        assert off[exact].max(initial=0) < 1e-9
        assert off[~s.conservative].max(initial=0) < 0.01
        # Conservative texels: exactly those whose square the triangle overlaps with positive
        # area (Sutherland-Hodgman; a 0.01-texel band for snapping), centre not covered.
        areas = np.zeros(width * height)
        wider = np.zeros(width * height)
        lo = np.floor(tri.min(axis=0)).astype(int) - 1
        hi = np.ceil(tri.max(axis=0)).astype(int) + 1
        for r in range(max(lo[1], 0), min(hi[1], height)):
            for c in range(max(lo[0], 0), min(hi[0], width)):
                areas[r * width + c] = clip_area(tri, c, c + 1, r, r + 1)
                wider[r * width + c] = clip_area(tri, c - 0.01, c + 1.01, r - 0.01, r + 1.01)
        assert np.all(s.mask.ravel()[areas > 1e-3])
        assert np.all(wider[s.texel] > 0)
        cons = s.texel[s.conservative]
        assert not np.any(inside[cons] & clear[cons])
        # Their point is the triangle's nearest point to the texel centre.
        nearest = np.where(inside[cons], 0.0, dist[cons])
        np.testing.assert_allclose(off[s.conservative], nearest, atol=1e-9)
        assert off[s.conservative].max(initial=0) <= np.sqrt(0.5) + 1e-9


def test_shared_diagonal_covered_once():
    size = 16
    lower = np.array([[0, 0], [1, 0], [1, 1]], float)  # the diagonal runs through centres
    upper = np.array([[0, 0], [1, 1], [0, 1]], float)
    a = lightmap.texel_samples(lower[None], lift(lower[None] * size), [0], size, size)
    b = lightmap.texel_samples(upper[None], lift(upper[None] * size), [1], size, size)
    ca, cb = set(a.texel[~a.conservative]), set(b.texel[~b.conservative])
    assert not ca & cb and len(ca | cb) == size * size
    diagonal = {k * size + k for k in range(size)}
    assert diagonal <= ca | cb
    both = lightmap.texel_samples(np.stack([lower, upper]), lift(np.stack([lower, upper]) * size),
                                  [0, 1], size, size)
    assert len(both.texel) == size * size and both.overlapping == 0
    assert not both.conservative.any() and both.mask.all()
    np.testing.assert_array_equal(np.sort(both.texel), np.arange(size * size))


def test_shared_edge_through_centres_of_a_quad():
    size = 16
    quad = np.array([[2.5, 1.5], [14.5, 3.5], [13.5, 12.5], [1.5, 9.5]])  # texel units
    tris = np.stack([quad[[0, 1, 2]], quad[[0, 2, 3]]])
    per = [lightmap.texel_samples((t / size)[None], lift(t[None]), [0], size, size) for t in tris]
    sets = [set(s.texel[~s.conservative]) for s in per]
    assert not sets[0] & sets[1]
    centres = texel_centres(size, size)
    # Centres on the shared diagonal (2.5, 1.5) + k (1, 1), k = 1..10.
    on_edge = {(1 + k) * size + (2 + k) for k in range(1, 11)}
    assert on_edge <= sets[0] | sets[1]
    inside = np.zeros(size * size, bool)
    near = np.zeros(size * size, bool)
    for t in tris:
        inside |= naive_inside_and_distance(centres, t)[0]
    for k in range(4):  # on the quad's outer boundary
        near |= segment_distance(centres, quad[k], quad[(k + 1) % 4]) < 1e-9
    expect = set(np.flatnonzero(inside & ~near))
    assert expect <= sets[0] | sets[1] <= set(np.flatnonzero(inside))
    both = lightmap.texel_samples(tris / size, lift(tris), [0, 0], size, size)
    assert both.overlapping == 0
    assert set(both.texel[~both.conservative]) == sets[0] | sets[1]


def test_fan_around_a_texel_centre_covers_each_texel_once():
    size = 16
    hub = np.array([7.5, 7.5])
    rim = np.array([[0, 0], [7.5, 0], [16, 0], [16, 7.5], [16, 16], [7.5, 16], [0, 16],
                    [0, 7.5]])
    tris = np.array([[hub, rim[k], rim[(k + 1) % 8]] for k in range(8)])
    per = [lightmap.texel_samples((t / size)[None], lift(t[None]), [k], size, size)
           for k, t in enumerate(tris)]
    counts = np.zeros(size * size, int)
    for s in per:
        np.add.at(counts, s.texel[~s.conservative], 1)
    np.testing.assert_array_equal(counts, 1)
    fan = lightmap.texel_samples(tris / size, lift(tris), np.arange(8), size, size)
    assert len(fan.texel) == size * size and fan.overlapping == 0 and not fan.conservative.any()


def test_thin_sliver_is_not_lost():
    width = height = 32
    # 0.2 texels wide, 20 long, diagonal: no centre may be inside, every texel it crosses
    # must still get a sample on it.
    tri = np.array([[5.0, 5.1], [25.0, 25.0], [25.0, 25.2]])
    s = lightmap.texel_samples((tri / width)[None], lift(tri[None]), [3], width, height)
    assert len(s.texel) >= 20
    uv_px = s.point[:, :2]
    _, d = naive_inside_and_distance(uv_px, tri)
    assert d.max() < 1e-9  # each point lies on the sliver (its boundary, here)
    for t in s.texel:
        r, c = divmod(int(t), width)
        assert clip_area(tri, c - 0.01, c + 1.01, r - 0.01, r + 1.01) > 0


def test_uncovered_texel_takes_the_nearest_touching_triangle():
    size = 8
    # Two slivers cross texel (row 5, col 2) (centre (2.5, 5.5)) without covering its centre:
    # triangle 0 runs 0.3 texels below the centre, triangle 1 0.1 above.
    below = np.array([[1.0, 5.15], [4.0, 5.15], [4.0, 5.2]])
    above = np.array([[1.0, 5.6], [4.0, 5.6], [4.0, 5.65]])
    tris = np.stack([below, above])
    s = lightmap.texel_samples(tris / size, lift(tris), [10, 11], size, size)
    k = int(np.flatnonzero(s.texel == 5 * size + 2)[0])
    assert s.conservative[k] and s.face_id[k] == 11 and s.triangle[k] == 1
    np.testing.assert_allclose(s.point[k, :2], [2.5, 5.6], atol=1e-12)
    # The same sliver twice: the tie goes to the lower triangle index.
    s = lightmap.texel_samples(np.stack([above, above]) / size, lift(np.stack([above, above])),
                               [12, 11], size, size)
    assert np.all(s.face_id == 12)


def test_overlapping_islands_are_counted_and_lowest_triangle_wins():
    size = 8
    t = np.array([[0.1, 0.1], [0.9, 0.1], [0.5, 0.9]])
    s = lightmap.texel_samples(np.stack([t, t]), lift(np.stack([t, t]) * size), [4, 9], size,
                               size)
    alone = lightmap.texel_samples(t[None], lift(t[None] * size), [4], size, size)
    assert s.overlapping == int((~alone.conservative).sum()) > 0
    assert np.all(s.face_id == 4)
    np.testing.assert_array_equal(s.texel, alone.texel)


def test_row_order_v0_is_row0(box):
    scene, walls, light, solver = box
    width, height = 32, 16
    # A light triangle mapped under v = 0.9 / height: row 0 only.
    quads = rect_quads((0.35, 0.999, 0.35), (0.3, 0, 0), (0, 0, 0.3), 1)
    world = quads[0][[0, 1, 2]][None]
    uv = np.array([[[0.0, 0.0], [0.5, 0.0], [0.5, 0.9 / height]]])
    first = scene.mesh_range(light)["first_face"]
    s = lightmap.texel_samples(uv, world, [first], width, height)
    assert np.all(s.row == 0) and s.mask[0].any() and not s.mask[1:].any()
    image = lightmap.bake(solver, s)
    assert image.shape == (height, width, 3) and image.dtype == np.float32
    assert np.all(image[0][s.mask[0]] >= 5.0)  # emission included
    assert not image[1:].any()
    # The back wall (z = 0, world (x, y) = (s, t) over its 3 x 3 quads) mapped onto the whole
    # map, uv = (s, t): the sample of texel (r, c) is at world (c + 0.5, r + 0.5) / size.
    o, u, v, mesh = walls["back"]
    quads = rect_quads(o, u, v, 3)
    uv = np.concatenate([q[[0, 1, 2]][:, :2] for q in quads] + [q[[0, 2, 3]][:, :2]
                                                               for q in quads]).reshape(-1, 3, 2)
    world = np.concatenate([q[[0, 1, 2]] for q in quads] + [q[[0, 2, 3]] for q in quads])
    world = world.reshape(-1, 3, 3)
    ids = np.tile(builders.mesh_faces(scene, mesh), 2)
    size = 30
    s = lightmap.texel_samples(uv, world, ids, size, size)
    assert len(s.texel) == size * size and not s.conservative.any()
    np.testing.assert_allclose(s.point[:, 1], (s.row + 0.5) / size, atol=1e-12)
    np.testing.assert_allclose(s.point[:, 0], (s.col + 0.5) / size, atol=1e-12)
    image = lightmap.bake(solver, s, block=1)
    bottom = solver.radiosity_at(ids[s.triangle[s.row == 0]], s.point[s.row == 0])
    np.testing.assert_array_equal(image[0], bottom.astype(np.float32))


def test_world_points_on_and_inside_their_faces(cornell):
    scene, solver, quads = cornell
    size = 256
    uv, world, face_id = builders.atlas_triangles(quads, 3, size)
    s = lightmap.texel_samples(uv, world, face_id, size, size)
    assert s.overlapping == 0
    scale = 559.2  # mm, the box's size
    lam, plane = world_barycentric(s.point, world[s.triangle])
    assert plane.max() < 1e-9 * scale
    assert lam.min() > -1e-9
    np.testing.assert_array_equal(s.face_id, face_id[s.triangle])
    # Texel count per triangle = its UV area x W x H within the boundary term.
    uvpx = uv * size
    e1, e2 = uvpx[:, 1] - uvpx[:, 0], uvpx[:, 2] - uvpx[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    perimeter = np.linalg.norm(uvpx - np.roll(uvpx, 1, axis=1), axis=2).sum(axis=1)
    count = np.bincount(s.triangle[~s.conservative], minlength=len(uv))
    assert np.all(np.abs(count - area) <= perimeter + 1)
    # Islands do not touch, so the sample count per island matches its UV area the same way.
    per_face = np.bincount(s.face_id[~s.conservative], minlength=len(quads))
    face_area = np.bincount(face_id, weights=area)
    face_perimeter = 4 * (size / 5 - 2)
    assert np.all(np.abs(per_face - face_area) <= face_perimeter + 1)


def test_chunking_does_not_change_the_result(cornell, monkeypatch):
    _, solver, quads = cornell
    uv, world, face_id = builders.atlas_triangles(quads, 2, 96)
    ref = lightmap.texel_samples(uv, world, face_id, 96, 96)
    monkeypatch.setattr(lightmap, "_CANDIDATE_BUDGET", 7)
    small = lightmap.texel_samples(uv, world, face_id, 96, 96)
    for name in ("texel", "face_id", "point", "triangle", "conservative", "mask"):
        np.testing.assert_array_equal(getattr(small, name), getattr(ref, name))
    np.testing.assert_array_equal(lightmap.bake(solver, ref, chunk=100), lightmap.bake(solver, ref))


# ---------------------------------------------------------------------------------------
# Sampling


def test_bake_equals_radiosity_at(cornell):
    scene, solver, quads = cornell
    size = 128
    uv, world, face_id = builders.atlas_triangles(quads, 2, size)
    s = lightmap.texel_samples(uv, world, face_id, size, size)
    image = lightmap.bake(solver, s, size, size, block=1)
    assert image.shape == (size, size, 3) and image.dtype == np.float32
    expect = solver.radiosity_at(s.face_id, s.point, gather=True).astype(np.float32)
    np.testing.assert_array_equal(image[s.row, s.col], expect)
    smooth = lightmap.bake(solver, s, size, size, gather=False)
    expect = solver.radiosity_at(s.face_id, s.point, gather=False).astype(np.float32)
    np.testing.assert_array_equal(smooth[s.row, s.col], expect)
    assert not image[~s.mask].any()
    # Emission is included: the light face (17, 12, 4) is at least its emission.
    light = s.face_id == scene.mesh_range(2)["first_face"]  # mesh 2 is "light"
    assert light.any() and np.all(image[s.row[light], s.col[light]] >= [17, 12, 4])


def test_gathered_bake_of_a_floor_under_a_square_light_is_rho_e_f():
    # The floor [0, 1]^2 (rho 0.5) under a unit square emitter at height 0.5 (rho 0): it
    # receives only the direct light, B = rho E F(x) with F by Lambert's formula. The
    # adaptive plan gathers some texels (within 1e-4 of the analytic value: the gather is
    # exact here but for the point's lift) and interpolates the others' reflected light,
    # each within the plan's tolerance of its own value (measured 5.6e-3 of the largest).
    scene = _hirad.Scene()
    builders.add_rect(scene, (0, 0, 0), (0, 0, 1), (1, 0, 0), 0.5)  # normal +y
    origin, u, v = (0, 0.5, 0), (1, 0, 0), (0, 0, 1)  # normal -y
    builders.add_rect(scene, origin, u, v, 0.0, 1.0)
    solver = builders.solve(scene, min_area=2e-3)
    floor = np.array([[[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]]], float)
    uv, world, face_id = builders.atlas_triangles(floor, 2, 96, cols=1)
    s = lightmap.texel_samples(uv, world, face_id, 96, 96)
    plan, gathered, recon = lightmap.gather_plan(solver, s)
    values = lightmap.plan_values(plan, gathered, recon)
    exact = 0.5 * builders.lambert_ff(s.point, (0, 1, 0), builders.rect_corners(origin, u, v))
    error = np.abs(values[:, 0] - exact) / exact
    print(f"\nfloor: {len(plan.gathered)} of {len(s.texel)} texels gathered; relative error "
          f"gathered {error[plan.gathered].max():.2e}, interpolated "
          f"{error[plan.interpolated].max():.2e}")
    assert len(plan.interpolated) > 0.6 * len(s.texel)
    assert error[plan.gathered].max() < 1e-4
    assert error[plan.interpolated].max() < lightmap.GATHER_TOLERANCE
    np.testing.assert_array_equal(recon, 0.0)  # no emission on the floor
    np.testing.assert_array_equal(values[:, 1], values[:, 0])


def box_quads(scene, walls):
    """(quads (Q, 4, 3), face ids (Q,)) of the lit box's walls, 3 x 3 quads a wall."""
    quads, ids = [], []
    for o, u, v, mesh in walls.values():
        quads.append(rect_quads(o, u, v, 3))
        ids.append(builders.mesh_faces(scene, mesh))
    return np.concatenate(quads), np.concatenate(ids)


def test_gather_plan_interpolates_within_a_face_and_matches_the_full_gather(box):
    # The lit box's walls of 3 x 3 quads, one island a quad: an interpolated texel's
    # corners lie on its own face, its weights are bilinear, and the image is within the
    # plan's tolerance of gathering every texel (relative L2 measured 2.8e-3, with the
    # per-texel gather's ray noise in it).
    scene, walls, light, solver = box
    quads, ids = box_quads(scene, walls)
    uv, world, local = builders.atlas_triangles(quads, 1, 256, cols=8)
    s = lightmap.texel_samples(uv, world, ids[local], 256, 256)
    plan, gathered, recon = lightmap.gather_plan(solver, s)
    face = s.face_id[plan.gathered]
    assert np.all(face[plan.corners] == s.face_id[plan.interpolated, None])
    np.testing.assert_allclose(plan.weights.sum(axis=1), 1.0, rtol=1e-12)
    assert plan.weights.min() >= 0
    assert len(np.intersect1d(plan.gathered, plan.interpolated)) == 0
    assert len(plan.gathered) + len(plan.interpolated) == len(s.texel)
    values = lightmap.plan_values(plan, gathered, recon)
    every = solver.radiosity_at(s.face_id, s.point, gather=True)
    np.testing.assert_array_equal(values[plan.gathered], every[plan.gathered])
    l2 = np.sqrt(((values - every) ** 2).sum() / (every ** 2).sum())
    print(f"\nbox: {len(plan.gathered) / len(s.texel):.1%} gathered, rel. L2 to every texel "
          f"gathered {l2:.2e}")
    assert l2 < 0.5 * lightmap.GATHER_TOLERANCE
    assert len(plan.gathered) < 0.6 * len(s.texel)


def test_bake_box_of_quads(box):
    scene, walls, light, solver = box
    quads, ids = box_quads(scene, walls)
    uv, world, local = builders.atlas_triangles(quads, 1, 200, cols=8)
    s = lightmap.texel_samples(uv, world, ids[local], 200, 200)
    # The smooth reconstruction: its spread bounds the quadrature error below (the gather's
    # ray noise would not).
    image = lightmap.bake(solver, s, gather=False)
    np.testing.assert_array_equal(image[s.mask], solver.radiosity_at(s.face_id, s.point,
                                                                      gather=False)
                                  .astype(np.float32))
    # Per quad, the mean over its centre texels (a uniform grid on its island, an affine image
    # of the quad) is a quadrature of the mean radiance over the quad: it matches a 100 x 100
    # midpoint-rule mean of radiosity_at within the boundary term, spread x (perimeter + 1) /
    # count (the texel count's own bound).
    g = (np.arange(100) + 0.5) / 100
    a, b = (x.reshape(-1, 1) for x in np.meshgrid(g, g))
    for k in range(len(ids)):
        sel = ~s.conservative & (s.face_id == ids[k])
        v = image[s.row[sel], s.col[sel]].astype(np.float64)
        q = quads[k]
        fine = solver.radiosity_at(ids[k], q[0] + a * (q[1] - q[0]) + b * (q[3] - q[0]),
                                   gather=False)
        island = uv[local == k] * 200
        perimeter = 2 * (np.ptp(island[..., 0]) + np.ptp(island[..., 1]))
        bound = np.ptp(fine, axis=0) * (perimeter + 1) / sel.sum() + 1e-7
        assert np.all(np.abs(v.mean(axis=0) - fine.mean(axis=0)) <= bound)


def test_bake_rejects_size_mismatch(cornell):
    _, solver, quads = cornell
    uv, world, face_id = builders.atlas_triangles(quads[:2], 1, 16)
    s = lightmap.texel_samples(uv, world, face_id, 16, 16)
    with pytest.raises(ValueError, match="width 32 does not match"):
        lightmap.bake(solver, s, 32, 16)


# ---------------------------------------------------------------------------------------
# Dilation


def test_dilate_matches_naive_and_fills_exact_rings():
    rng = np.random.default_rng(5)
    h, w = 23, 31
    mask = np.zeros((h, w), bool)
    mask[3:7, 4:9] = True
    mask[15, 20] = True
    mask[10:13, 25:31] = True
    mask[0, 0] = True
    image = np.where(mask[..., None], rng.uniform(0.1, 4.0, (h, w, 3)), 0).astype(np.float32)
    filled = np.argwhere(mask)
    rr, cc = np.mgrid[:h, :w]
    cheb = np.min(np.maximum(np.abs(rr[..., None] - filled[:, 0]),
                             np.abs(cc[..., None] - filled[:, 1])), axis=-1)
    for margin in (0, 1, 2, 5):
        out, grown = lightmap.dilate(image, mask, margin)
        assert out.dtype == np.float32 and out.shape == image.shape
        np.testing.assert_array_equal(grown, cheb <= margin)
        ref, ref_mask = naive_dilate(image, mask, margin)
        np.testing.assert_array_equal(ref_mask, grown)
        np.testing.assert_allclose(out, ref, rtol=1e-6)
        # Interior texels are bit-identical.
        np.testing.assert_array_equal(out[mask].view(np.uint32), image[mask].view(np.uint32))
        assert not out[~grown].any()
    # (H, W) images work the same; the inputs are not modified.
    out2, _ = lightmap.dilate(image[..., 1], mask, 2)
    np.testing.assert_array_equal(out2, lightmap.dilate(image, mask, 2)[0][..., 1])
    assert not image[~mask].any()


def test_dilate_rejects_bad_input():
    img = np.zeros((4, 5, 3), np.float32)
    with pytest.raises(ValueError, match="filled_mask must be bool of shape"):
        lightmap.dilate(img, np.zeros((5, 4), bool), 1)
    with pytest.raises(ValueError, match="margin_px must be an int >= 0"):
        lightmap.dilate(img, np.zeros((4, 5), bool), -1)


def test_seam_between_two_islands_of_one_face(box):
    """The floor quad's two triangles on two UV islands: along the seam (its diagonal) the
    texels of both islands, and bilinear lookups after dilation, give the solver's radiance
    at the seam within L * (distance of the samples from the seam), L the radiance's largest
    slope on the floor (measured by finite differences of radiosity_at). The smooth
    reconstruction (gather=False) throughout: the gather's ray noise has no slope bound."""
    scene, walls, light, solver = box
    o, u, v, mesh = walls["floor"]
    floor = rect_quads(o, u, v, 3)[4]  # the middle floor quad, under the light
    face = builders.mesh_faces(scene, mesh)[4]
    size = 128
    param = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    ta, tb = [0, 1, 2], [0, 2, 3]
    uv = np.stack([0.05 + 0.4 * param[ta], [0.55, 0.05] + 0.4 * param[tb]])
    world = np.stack([floor[ta], floor[tb]])
    s = lightmap.texel_samples(uv, world, [face, face], size, size)
    image = lightmap.bake(solver, s, gather=False)
    texel_world = np.linalg.norm(floor[1] - floor[0]) / (0.4 * size)  # world units per texel

    # Largest slope of the radiance on the face (the reconstruction is piecewise linear).
    g = np.linspace(0, 1, 201)
    a, b = np.meshgrid(g, g, indexing="ij")
    pts = (floor[0] + a[..., None] * (floor[1] - floor[0]) + b[..., None] * (floor[3] - floor[0]))
    rad = solver.radiosity_at(face, pts.reshape(-1, 3), gather=False).reshape(201, 201, 3)
    step = np.linalg.norm(floor[1] - floor[0]) / 200
    slope = max(np.abs(np.diff(rad, axis=0)).max(), np.abs(np.diff(rad, axis=1)).max()) / step
    lipschitz = 1.5 * np.sqrt(2) * slope  # |grad| <= sqrt(2) x the largest axis slope
    f32 = 2.0**-22 * rad.max()

    # Texels within 1.5 texels of the seam on either island.
    seam0, seam1 = floor[0], floor[2]
    d = seam1 - seam0
    t = np.clip((s.point - seam0) @ d / (d @ d), 0, 1)
    proj = seam0 + t[:, None] * d
    dist = np.linalg.norm(s.point - proj, axis=1)
    centre = texel_centres(size, size)[s.texel]
    island_b = centre[:, 0] > size / 2
    shift = np.where(island_b[:, None], [0.55 * size, 0.05 * size], [0.05 * size] * 2)
    off = centre - shift
    near_seam = np.abs(off[:, 0] - off[:, 1]) / np.sqrt(2) < 1.5
    assert near_seam[island_b].sum() > 40 and near_seam[~island_b].sum() > 40
    assert dist[near_seam].max() <= (1.5 + np.sqrt(0.5)) * texel_world + 1e-12
    truth = solver.radiosity_at(face, proj[near_seam], gather=False)
    err = np.abs(image[s.row[near_seam], s.col[near_seam]] - truth).max(axis=1)
    assert np.all(err <= lipschitz * dist[near_seam] + f32)

    # Bilinear lookups at seam points on both islands, with and without margins.
    k = np.linspace(0.05, 0.95, 60)
    seam_world = seam0 + k[:, None] * d
    truth = solver.radiosity_at(face, seam_world, gather=False)
    uva = np.column_stack([0.05 + 0.4 * k, 0.05 + 0.4 * k])
    uvb = uva + [0.5, 0.0]
    bound = lipschitz * 3 * np.sqrt(2) * texel_world + f32  # footprint within 3 sqrt2 texels
    dilated, _ = lightmap.dilate(image, s.mask, 4)
    ea = np.abs(bilinear(dilated, uva) - truth).max()
    eb = np.abs(bilinear(dilated, uvb) - truth).max()
    eab = np.abs(bilinear(dilated, uva) - bilinear(dilated, uvb)).max()
    print(f"seam: slope bound {bound:.4g}, island A {ea:.4g}, B {eb:.4g}, A-B {eab:.4g}")
    assert ea <= bound and eb <= bound and eab <= 2 * bound
    # Without margins the lookups blend in the black background.
    raw = max(np.abs(bilinear(image, uva) - truth).max(),
              np.abs(bilinear(image, uvb) - truth).max())
    assert raw > 5 * bound


# ---------------------------------------------------------------------------------------
# sRGB display conversion


def test_srgb_known_points():
    lin = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0031308] * 3, [0.5] * 3])
    out = lightmap.to_display_8bit(lin, 0.0)
    assert out.dtype == np.uint8 and out.shape == (4, 4)
    np.testing.assert_array_equal(out[:, 0], [0, 255, 10, 188])
    np.testing.assert_array_equal(out[:, 3], 255)
    # IEC 61966-2-1: the knee 0.0031308 encodes to 0.04045 (= 10.31 / 255) on both branches.
    knee = 0.0031308
    assert abs(lightmap.srgb_encode(knee) - 0.04045) < 1e-6
    assert abs((1.055 * knee ** (1 / 2.4) - 0.055) - 12.92 * knee) < 1e-7
    assert abs(lightmap.srgb_encode(0.5) * 255 - 187.516) < 1e-3
    assert abs(lightmap.srgb_decode(0.04045) - knee) < 1e-7
    # Exposure: 2 stops up takes 0.25 to 1.0; out-of-range clips.
    np.testing.assert_array_equal(lightmap.to_display_8bit([[0.25, 0.125, 9.0]], 2.0)[0],
                                  [255, 188, 255, 255])
    np.testing.assert_array_equal(lightmap.to_display_8bit([[-1.0, 0, 0, 0.2]])[0], [0, 0, 0, 255])


def test_srgb_round_trip():
    codes = np.arange(256, dtype=np.uint8)
    rgb = np.stack([codes] * 3, axis=-1)
    for stops in (0.0, -1.5, 3.0):
        back = lightmap.to_display_8bit(lightmap.from_display_8bit(rgb, stops), stops)
        np.testing.assert_array_equal(back[..., :3], rgb)
    rng = np.random.default_rng(2)
    lin = rng.uniform(0, 1, (1000, 3)) ** 3
    enc = lightmap.srgb_encode(lin)
    again = lightmap.srgb_encode(lightmap.from_display_8bit(lightmap.to_display_8bit(lin)))
    assert np.abs(again - enc).max() <= 0.5 / 255 + 1e-12
    np.testing.assert_allclose(lightmap.srgb_decode(enc), lin, rtol=1e-12, atol=1e-15)


def test_to_rgba_float():
    img = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    out = lightmap.to_rgba_float(img)
    assert out.shape == (2, 3, 4) and out.dtype == np.float32
    np.testing.assert_array_equal(out[..., :3], img)
    np.testing.assert_array_equal(out[..., 3], 1.0)


# ---------------------------------------------------------------------------------------
# Resolution


def test_surface_area_and_lightmap_size(cornell):
    tris = np.array([[[0, 0, 0], [2, 0, 0], [0, 3, 0]], [[0, 0, 1], [0, 0, 2], [0, 5, 1]]], float)
    assert lightmap.surface_area(tris) == pytest.approx(3.0 + 2.5)
    _, _, quads = cornell
    floor = quads[0]
    expect = 0.5 * np.linalg.norm(np.cross(floor[2] - floor[0], floor[1] - floor[3]))
    world = np.stack([floor[[0, 1, 2]], floor[[0, 2, 3]]])
    assert lightmap.surface_area(world) == pytest.approx(expect, rel=1e-6)  # planar quad
    assert lightmap.lightmap_size(1.0, 100) == 128
    assert lightmap.lightmap_size(1.0, 100, power_of_two=False) == 100
    assert lightmap.lightmap_size(1.0, 100, power_of_two=False, fill=0.25) == 200
    assert lightmap.lightmap_size(1.0, 128) == 128
    assert lightmap.lightmap_size(1e-4, 10) == 16
    assert lightmap.lightmap_size(1e6, 10) == 4096
    assert lightmap.lightmap_size(4.0, 300, max_size=512, power_of_two=False) == 512
    assert lightmap.lightmap_size(0.0, 10, min_size=1) == 1
    with pytest.raises(ValueError, match="fill must be in"):
        lightmap.lightmap_size(1.0, 10, fill=0)
    with pytest.raises(ValueError, match="texels_per_unit must be finite"):
        lightmap.lightmap_size(1.0, np.nan)


# ---------------------------------------------------------------------------------------
# Bad input


def test_texel_samples_rejects_bad_input():
    uv = np.zeros((4, 3, 2))
    uv[:, 1, 0] = uv[:, 2, 1] = 0.5
    world = np.zeros((4, 3, 3))
    ids = np.arange(4)
    with pytest.raises(ValueError, match=r"uv must have shape \(T, 3, 2\)"):
        lightmap.texel_samples(uv[..., :1], world, ids, 8, 8)
    with pytest.raises(ValueError, match=r"world must have shape \(4, 3, 3\)"):
        lightmap.texel_samples(uv, world[:3], ids, 8, 8)
    with pytest.raises(ValueError, match=r"face_id must have shape \(4,\)"):
        lightmap.texel_samples(uv, world, ids[:2], 8, 8)
    with pytest.raises(ValueError, match="face_id must be integers"):
        lightmap.texel_samples(uv, world, ids * 1.0, 8, 8)
    bad = world.copy()
    bad[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="world of triangle 2 is not finite"):
        lightmap.texel_samples(uv, bad, ids, 8, 8)
    bad = uv.copy()
    bad[3, 0, 1] = 1e9
    with pytest.raises(ValueError, match="uv of triangle 3 is outside"):
        lightmap.texel_samples(bad, world, ids, 8, 8)
    with pytest.raises(ValueError, match="face_id of triangle 1 is negative"):
        lightmap.texel_samples(uv, world, [0, -1, 2, 3], 8, 8)
    with pytest.raises(ValueError, match=r"lightmap width 0 is outside \[1, 16384\]"):
        lightmap.texel_samples(uv, world, ids, 0, 8)
    with pytest.raises(ValueError, match="lightmap height must be an int"):
        lightmap.texel_samples(uv, world, ids, 8, 8.0)
    with pytest.raises(ValueError, match="to_display_8bit image holds NaN"):
        lightmap.to_display_8bit([[np.nan, 0, 0]])


def test_empty_and_off_map_triangles():
    s = lightmap.texel_samples(np.zeros((0, 3, 2)), np.zeros((0, 3, 3)), np.zeros(0, int), 8, 4)
    assert len(s.texel) == 0 and s.mask.shape == (4, 8) and not s.mask.any()
    off = np.array([[[1.5, 1.5], [2.0, 1.5], [2.0, 2.0]], [[0.2, 0.2], [0.2, 0.2], [0.6, 0.6]]])
    s = lightmap.texel_samples(off, np.zeros((2, 3, 3)), [0, 1], 8, 8)  # outside; zero area
    assert len(s.texel) == 0
    # A triangle half off the map keeps its texels on the map (the UV area there).
    half = np.array([[[-0.5, 0.0], [0.5, 0.0], [0.5, 1.0]]])
    s = lightmap.texel_samples(half, lift(half * 8), [0], 8, 8)
    # On the map: x in [0, 4] texels under y = x + 4. Centres (c + 0.5, r + 0.5) with r <= c + 4
    # for c = 0..3: 5 + 6 + 7 + 8 = 26, those with r = c + 4 lying on the (owned, downward)
    # hypotenuse; none on the edge x = 4.
    assert (~s.conservative).sum() == 26
    assert np.all(s.col < 4) and np.all(s.col[~s.conservative] < 4)
