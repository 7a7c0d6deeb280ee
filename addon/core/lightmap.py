"""Lightmap baking without Blender: texel rasterisation in UV space, bulk sampling of the
solver, margin dilation and the 8-bit display conversion (`hirad.bake_lightmaps`).

The Blender glue makes the UV map, collects an object's loop triangles and hands this module
plain numpy arrays; it gets back images to store in `bpy.types.Image` objects.

Conventions used throughout:

- A lightmap is an (H, W) grid of texels. Texel (row r, column c) covers
  u in [c / W, (c + 1) / W] and v in [r / H, (r + 1) / H]; its centre is
  ((c + 0.5) / W, (r + 0.5) / H). **Row 0 is v = 0, the bottom row**: the order of Blender's
  `image.pixels`, so `image.reshape(-1)` (RGBA after `to_rgba_float`) can be written with
  `image.pixels.foreach_set` without flipping.
- A flat texel index is `r * W + c`.
- Radiance is W sr^-1 m^-2 (Blender's Emission colour x strength), linear, emission included.
  World positions are in scene units.

Rasterisation (`texel_samples`) snaps UVs to a grid of 1/SUBPIXEL texel and decides coverage
with exact int64 edge functions and a fill rule, as GPU rasterisers do, so two triangles
sharing an edge (or a fan sharing a vertex) cover every texel centre on it exactly once.
A second, conservative pass gives a value to every texel whose square a triangle overlaps
but whose centre no triangle covers (thin slivers, island borders): the nearest point of the
nearest such triangle. Sample positions are interpolated from the unsnapped UVs.
"""

from dataclasses import dataclass

import numpy as np

SUBPIXEL = 256  # snapping grid of the rasteriser, steps per texel (a power of two)
MAX_SIZE = 16384  # largest width or height texel_samples accepts (int64 edge functions)
MAX_ABS_UV = 64.0  # |u|, |v| bound that keeps the edge functions inside int64
_CANDIDATE_BUDGET = 1 << 20  # candidate texels tested per vectorised step (memory bound)


@dataclass(frozen=True)
class TexelSamples:
    """The texels of one lightmap that triangles cover, with a world point for each.

    width, height: the lightmap size in texels.
    texel: (N,) int64 flat texel index r * width + c, sorted ascending, each texel once.
    face_id: (N,) int64 scene face id of the triangle that gave the texel its point.
    point: (N, 3) float64 world point (scene units) on that triangle, where the solver is read.
    triangle: (N,) int64 index of that triangle in the arrays given to texel_samples.
    conservative: (N,) bool; False: the texel centre lies inside the triangle and `point` is
        its image; True: no triangle covers the centre, and `point` is the image of the
        triangle's UV point nearest to the centre (the triangle overlaps the texel).
    mask: (height, width) bool, True for the N texels above (the "filled" mask of `dilate`).
    overlapping: number of texel centres covered by more than one triangle (overlapping UV
        islands: the lowest triangle index wins). 0 for a valid lightmap UV map.
    """

    width: int
    height: int
    texel: np.ndarray
    face_id: np.ndarray
    point: np.ndarray
    triangle: np.ndarray
    conservative: np.ndarray
    mask: np.ndarray
    overlapping: int

    @property
    def row(self):
        """(N,) int64 image row of each texel (0 = bottom, v = 0)."""
        return self.texel // self.width

    @property
    def col(self):
        """(N,) int64 image column of each texel (0 = left, u = 0)."""
        return self.texel % self.width


# ---------------------------------------------------------------------------------------
# Input validation


def _check_size(width, height):
    for name, n in (("width", width), ("height", height)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise ValueError(f"lightmap {name} must be an int, got {n!r}")
        if not 1 <= n <= MAX_SIZE:
            raise ValueError(f"lightmap {name} {n} is outside [1, {MAX_SIZE}]")
    return int(width), int(height)


def _first_bad(bad):
    """Index of the first True of a (T, ...) bool array reduced over trailing axes."""
    return int(np.argmax(bad.reshape(len(bad), -1).any(axis=1)))


def _check_triangles(uv, world, face_id):
    uv = np.asarray(uv, dtype=np.float64)
    world = np.asarray(world, dtype=np.float64)
    face_id = np.asarray(face_id)
    if uv.ndim != 3 or uv.shape[1:] != (3, 2):
        raise ValueError(f"uv must have shape (T, 3, 2), got {uv.shape}")
    t = len(uv)
    if world.shape != (t, 3, 3):
        raise ValueError(f"world must have shape ({t}, 3, 3) to match uv, got {world.shape}")
    if face_id.shape != (t,):
        raise ValueError(f"face_id must have shape ({t},) to match uv, got {face_id.shape}")
    if t and not np.issubdtype(face_id.dtype, np.integer):
        raise ValueError(f"face_id must be integers, got dtype {face_id.dtype}")
    face_id = face_id.astype(np.int64)
    for name, a in (("uv", uv), ("world", world)):
        bad = ~np.isfinite(a)
        if bad.any():
            raise ValueError(f"{name} of triangle {_first_bad(bad)} is not finite (NaN or inf)")
    bad = np.abs(uv) > MAX_ABS_UV
    if bad.any():
        i = _first_bad(bad)
        raise ValueError(f"uv of triangle {i} is outside [-{MAX_ABS_UV}, {MAX_ABS_UV}]: {uv[i]}")
    if (face_id < 0).any():
        i = int(np.argmax(face_id < 0))
        raise ValueError(f"face_id of triangle {i} is negative ({face_id[i]})")
    return uv, world, face_id


# ---------------------------------------------------------------------------------------
# Vectorised helpers


def _expand(counts):
    """For items with counts (M,) >= 0: owner (sum,) item index and local (sum,) 0..count-1."""
    owner = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    local = np.arange(len(owner)) - starts[owner]
    return owner, local


def _chunks(counts):
    """Slices (start, stop) of consecutive items whose counts sum to _CANDIDATE_BUDGET or
    less (an item larger than the budget gets a slice of its own)."""
    budget = _CANDIDATE_BUDGET
    ends = np.cumsum(counts)
    start = 0
    n = len(counts)
    while start < n:
        base = ends[start - 1] if start else 0
        stop = int(np.searchsorted(ends, base + budget, side="right"))
        stop = max(stop, start + 1)
        yield start, stop
        start = stop


def _slab_x_range(p, y0, y1):
    """x extent of triangles p (M, 3, 2) float inside horizontal slabs y0 <= y <= y1 (M,).

    The extreme x of a triangle cut by a slab lies on the triangle's edges, so it is the
    extent of the three edges clipped to the slab. Returns xmin, xmax (M,) (inf, -inf where
    the slab misses the triangle)."""
    a = p
    b = np.roll(p, -1, axis=1)
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    y0, y1 = y0[:, None], y1[:, None]
    hits = (np.maximum(ay, by) >= y0) & (np.minimum(ay, by) <= y1)
    dy = by - ay
    flat = dy == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (y0 - ay) / dy
        t1 = (y1 - ay) / dy
    tlo = np.clip(np.minimum(t0, t1), 0.0, 1.0)
    thi = np.clip(np.maximum(t0, t1), 0.0, 1.0)
    xa = np.where(flat, ax, ax + tlo * (bx - ax))
    xb = np.where(flat, bx, ax + thi * (bx - ax))
    lo = np.where(hits, np.minimum(xa, xb), np.inf).min(axis=1)
    hi = np.where(hits, np.maximum(xa, xb), -np.inf).max(axis=1)
    return lo, hi


def _edge_coefficients(q):
    """Integer edge functions of triangles q (T, 3, 2) int64: E_i(x, y) = A_i x + B_i y + C_i
    is twice the signed area of (point, v_i+1, v_i+2), so E_i / sum(E) is the barycentric
    weight of corner i. Returns A, B, C (T, 3) int64."""
    a = np.roll(q, -1, axis=1)  # v_i+1
    b = np.roll(q, -2, axis=1)  # v_i+2
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    return -dy, dx, dy * a[..., 0] - dx * a[..., 1]


def _barycentric_coefficients(tri):
    """Affine barycentric coordinates of triangles tri (T, 3, 2) float: weight i of point
    (x, y) is c[:, i, 0] x + c[:, i, 1] y + c[:, i, 2]. Returns c (T, 3, 3) and flat (T,) bool,
    True for a zero float area (a sliver that snapping made non-degenerate), whose
    coefficients give 1/3 each."""
    a = np.roll(tri, -1, axis=1)  # weight i is the area of (point, v_i+1, v_i+2)
    b = np.roll(tri, -2, axis=1)
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    c = np.stack([-dy, dx, dy * a[..., 0] - dx * a[..., 1]], axis=-1)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    total = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # twice the signed area
    flat = total == 0
    c = c / np.where(flat, 1.0, total)[:, None, None]
    c[flat] = [0.0, 0.0, 1.0 / 3.0]
    return c, flat


def _raw_barycentric(p, c):
    """Unclipped barycentric weights (n, 3) of points p (n, 2) by coefficients c (n, 3, 3)."""
    return c[..., 0] * p[:, 0, None] + c[..., 1] * p[:, 1, None] + c[..., 2]


def _clip_barycentric(lam):
    """Weights (n, 3) clipped to >= 0 and renormalised: the point moves into the triangle."""
    lam = np.maximum(lam, 0.0)
    return lam / lam.sum(axis=1, keepdims=True)


def _nearest_on_triangle(p, tri, c, flat):
    """Nearest points of triangles tri (n, 3, 2) float to points p (n, 2), with the
    triangles' barycentric coefficients c (n, 3, 3) and flat (n,) flags: returns distance (n,)
    and barycentric weights (n, 3) of the nearest point."""
    raw = _raw_barycentric(p, c)
    inside = (raw >= 0).all(axis=1) & ~flat
    a = np.roll(tri, -1, axis=1)  # edge i runs from v_i+1 to v_i+2 (opposite corner i)
    d = np.roll(tri, -2, axis=1) - a
    dd = np.einsum("nkc,nkc->nk", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("nkc,nkc->nk", p[:, None, :] - a, d) / dd
    t = np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0)
    dist = np.linalg.norm(a + t[..., None] * d - p[:, None, :], axis=2)
    k = np.argmin(dist, axis=1)
    n = np.arange(len(p))
    lam = np.zeros((len(p), 3))
    tk = t[n, k]
    lam[n, (k + 1) % 3] = 1.0 - tk
    lam[n, (k + 2) % 3] = tk
    # A centre inside the float triangle but outside the snapped one (or on an edge whose
    # owner lies outside the map) is its own nearest point.
    lam = np.where(inside[:, None], _clip_barycentric(raw), lam)
    return np.where(inside, 0.0, dist[n, k]), lam


# ---------------------------------------------------------------------------------------
# Rasterisation


def _centre_pass(q, coef, thresh, uvpx, bary, flat, width, height):
    """Texels whose centre lies inside a snapped triangle, by the fill rule.

    q (T, 3, 2) int64 snapped counter-clockwise corners; coef = (A, B, C) (T, 3) int64;
    thresh (T, 3) int64: E_i must be >= thresh_i (0 on owned edges, 1 elsewhere);
    uvpx (T, 3, 2) the unsnapped corners in texel units, bary and flat their
    _barycentric_coefficients.
    Returns tri, texel (n,) int64 and weights (n, 3), in triangle order.

    On the row of centres y = r s + h, E_i(c s + h, y) >= thresh_i is K c + R >= 0 with
    K = A_i s: an exact integer bound on the column c per edge, so every candidate is a hit.
    """
    s, h = SUBPIXEL, SUBPIXEL // 2
    A, B, C = coef
    ymin, ymax = q[..., 1].min(axis=1), q[..., 1].max(axis=1)
    r0 = np.maximum(-((h - ymin) // s), 0)  # first row whose centre y = r*s + h >= ymin
    r1 = np.minimum((ymax - h) // s, height - 1)
    rows = np.maximum(r1 - r0 + 1, 0)
    out_tri, out_texel, out_lam = [], [], []
    for t0, t1 in _chunks(rows):
        pt, local = _expand(rows[t0:t1])
        pt += t0
        prow = r0[pt] + local
        yc = prow * s + h
        lo = np.zeros(len(pt), np.int64)
        hi = np.full(len(pt), width - 1, np.int64)
        for i in range(3):
            k = A[pt, i] * s
            r = A[pt, i] * h + B[pt, i] * yc + C[pt, i] - thresh[pt, i]
            safe = np.where(k == 0, 1, k)
            lo = np.where(k > 0, np.maximum(lo, -(r // safe)), lo)  # c >= ceil(-r / k)
            hi = np.where(k < 0, np.minimum(hi, r // -safe), hi)  # c <= floor(r / -k)
            hi = np.where((k == 0) & (r < 0), -1, hi)
        cols = np.maximum(hi - lo + 1, 0)
        for p0, p1 in _chunks(cols):
            owner, local_c = _expand(cols[p0:p1])
            owner += p0
            tri = pt[owner]
            row = prow[owner]
            col = lo[owner] + local_c
            centre = np.column_stack([col + 0.5, row + 0.5])
            lam = _raw_barycentric(centre, bary[tri])
            # A centre inside the snapped triangle but just outside the unsnapped one (within
            # 1/SUBPIXEL texel) moves to the nearest point of the unsnapped triangle.
            out = np.flatnonzero((lam < 0).any(axis=1) | flat[tri])
            lam[out] = _nearest_on_triangle(centre[out], uvpx[tri[out]], bary[tri[out]],
                                            flat[tri[out]])[1]
            out_tri.append(tri)
            out_texel.append(row * width + col)
            out_lam.append(lam)
    if not out_tri:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    return np.concatenate(out_tri), np.concatenate(out_texel), np.concatenate(out_lam)


def _touch_pass(q, coef, uvpx, bary, flat, covered, width, height):
    """Texels not in `covered` (H*W,) bool whose square a snapped triangle overlaps (positive
    area, separating-axis test in exact integers). Each gets the nearest point (to its centre)
    of the nearest overlapping triangle, ties to the lower triangle index. q, coef as in
    _centre_pass; uvpx (T, 3, 2) the unsnapped corners in texel units, bary and flat their
    _barycentric_coefficients. Returns tri, texel (n,) int64 and weights (n, 3)."""
    s, h = SUBPIXEL, SUBPIXEL // 2
    A, B, C = coef
    reach = (np.abs(A) + np.abs(B)) * h  # max of E_i over a texel square minus E_i(centre)
    xmin, xmax = q[..., 0].min(axis=1), q[..., 0].max(axis=1)
    ymin, ymax = q[..., 1].min(axis=1), q[..., 1].max(axis=1)
    r0 = np.maximum(ymin // s, 0)
    r1 = np.minimum(-((-ymax) // s) - 1, height - 1)
    rows = np.maximum(r1 - r0 + 1, 0)
    qf = q.astype(np.float64)
    out_tri, out_texel, out_dist, out_lam = [], [], [], []
    for t0, t1 in _chunks(rows):
        pt, local = _expand(rows[t0:t1])
        pt += t0
        prow = r0[pt] + local
        y0 = (prow * s).astype(np.float64)
        xlo, xhi = _slab_x_range(qf[pt], y0, y0 + s)
        c0 = np.maximum(np.floor(xlo / s - 1e-6), 0).astype(np.int64)
        c1 = np.minimum(np.ceil(xhi / s + 1e-6) - 1, width - 1).astype(np.int64)
        cols = np.maximum(c1 - c0 + 1, 0)
        for p0, p1 in _chunks(cols):
            owner, local_c = _expand(cols[p0:p1])
            owner += p0
            tri = pt[owner]
            row = prow[owner]
            col = c0[owner] + local_c
            texel = row * width + col
            keep = ~covered[texel]
            tri, row, col, texel = tri[keep], row[keep], col[keep], texel[keep]
            x0, y0c = col * s, row * s
            overlap = (xmin[tri] < x0 + s) & (xmax[tri] > x0) & (ymin[tri] < y0c + s)
            overlap &= ymax[tri] > y0c
            e = A[tri] * (x0 + h)[:, None] + B[tri] * (y0c + h)[:, None] + C[tri]
            overlap &= (e + reach[tri] > 0).all(axis=1)
            tri, row, col, texel = tri[overlap], row[overlap], col[overlap], texel[overlap]
            centre = np.column_stack([col + 0.5, row + 0.5])
            dist, lam = _nearest_on_triangle(centre, uvpx[tri], bary[tri], flat[tri])
            out_tri.append(tri)
            out_texel.append(texel)
            out_dist.append(dist)
            out_lam.append(lam)
    if not out_tri:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    tri, texel = np.concatenate(out_tri), np.concatenate(out_texel)
    dist, lam = np.concatenate(out_dist), np.concatenate(out_lam)
    order = np.lexsort((tri, dist, texel))
    sorted_texel = texel[order]
    first = np.ones(len(order), bool)
    first[1:] = sorted_texel[1:] != sorted_texel[:-1]
    pick = order[first]
    return tri[pick], texel[pick], lam[pick]


def texel_samples(uv, world, face_id, width, height):
    """Rasterises an object's triangles into a width x height lightmap.

    uv: (T, 3, 2) float, each triangle's corner UVs in the lightmap UV map ([0, 1] is the
        image; parts outside are clipped; |uv| <= MAX_ABS_UV).
    world: (T, 3, 3) float, the same corners in world space (scene units).
    face_id: (T,) int >= 0, the scene face id (as returned by Scene.add_mesh) of each
        triangle, i.e. of the polygon the loop triangle belongs to.
    width, height: lightmap size in texels, 1..MAX_SIZE.

    A texel whose centre lies inside a triangle gets the barycentric image of its centre.
    Centres on a shared edge or vertex go to exactly one triangle (edges owned by their
    triangle: the left edges and the bottom horizontal ones of a counter-clockwise triangle in
    (u, v), in exact snapped arithmetic). A texel whose square overlaps a triangle but whose
    centre no triangle covers gets the image of the triangle's nearest UV point to its centre
    (nearest triangle wins). Triangles with zero area in UV (after snapping to 1/SUBPIXEL
    texel) have no texels.

    Returns TexelSamples (see its fields). Raises ValueError on bad shapes, NaN/inf, UVs out
    of bounds, negative face ids or sizes out of range, naming the argument and triangle.
    """
    width, height = _check_size(width, height)
    uv, world, face_id = _check_triangles(uv, world, face_id)
    uvpx = uv * np.array([width, height], dtype=np.float64)
    q = np.rint(uvpx * SUBPIXEL).astype(np.int64)
    area2 = (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 2, 0] - q[:, 0, 0]) * (
        q[:, 1, 1] - q[:, 0, 1]
    )
    # Counter-clockwise in (u, v), so the inside is E_i >= 0; swapping two corners keeps the
    # barycentric interpolation of world positions.
    corner = np.where((area2 < 0)[:, None], [0, 2, 1], [0, 1, 2])[:, :, None]
    q, uvpx, world = (np.take_along_axis(a, corner, axis=1) for a in (q, uvpx, world))
    live = np.flatnonzero(area2 != 0)
    ql, uvl = q[live], uvpx[live]
    coef = _edge_coefficients(ql)
    # Fill rule: edge i (v_i+1 -> v_i+2) owns the centres on it if it points down, or
    # points right when horizontal. An edge shared by two counter-clockwise triangles runs
    # both ways, so exactly one of them owns it.
    dx, dy = coef[1], -coef[0]
    owns = (dy < 0) | ((dy == 0) & (dx > 0))
    thresh = np.where(owns, 0, 1).astype(np.int64)

    bary, flat = _barycentric_coefficients(uvl)
    c_tri, c_texel, c_lam = _centre_pass(ql, coef, thresh, uvl, bary, flat, width, height)
    texel_u, first = np.unique(c_texel, return_index=True)  # first = lowest triangle
    overlapping = len(c_texel) - len(texel_u)
    c_tri, c_texel, c_lam = c_tri[first], texel_u, c_lam[first]
    covered = np.zeros(width * height, bool)
    covered[c_texel] = True

    t_tri, t_texel, t_lam = _touch_pass(ql, coef, uvl, bary, flat, covered, width, height)

    tri_local = np.concatenate([c_tri, t_tri])
    texel = np.concatenate([c_texel, t_texel])
    lam = np.concatenate([c_lam, t_lam])
    conservative = np.concatenate([np.zeros(len(c_tri), bool), np.ones(len(t_tri), bool)])
    order = np.argsort(texel, kind="stable")
    tri = live[tri_local[order]]
    lam = lam[order]
    point = np.einsum("nk,nkc->nc", lam, world[tri])
    mask = np.zeros(width * height, bool)
    mask[texel] = True
    return TexelSamples(
        width=width,
        height=height,
        texel=texel[order],
        face_id=face_id[tri],
        point=point,
        triangle=tri,
        conservative=conservative[order],
        mask=mask.reshape(height, width),
        overlapping=int(overlapping),
    )


# ---------------------------------------------------------------------------------------
# Sampling


# The final gather (radiosity_at with gather=True) costs tens of microseconds a point. The
# reflected light it gives varies slowly but at the edges of shadows and lights, so it is
# gathered adaptively in texel space, as an image is refined: a block of GATHER_BLOCK x
# GATHER_BLOCK texels is gathered at its corners, its centre and its edges' midpoints; if
# every one of those five is within GATHER_TOLERANCE of the block's radiance from the
# bilinear value of the corners, and all nine lie on the texel's own face, the block's
# texels interpolate its corners' reflected light; else it is split in four, down to
# blocks of 2, and the texels left (edges, island borders, other faces) are gathered each.
# A texel's emission is always its own (exact: emission_at), so a light's or a mask's edge
# stays sharp.
GATHER_BLOCK = 8
GATHER_TOLERANCE = 0.02

# The add-on's Final Gather setting -> bake's arguments.
GATHER_MODES = {"ADAPTIVE": {"gather": True, "block": GATHER_BLOCK},
                "EVERY_TEXEL": {"gather": True, "block": 1},
                "OFF": {"gather": False}}


@dataclass(frozen=True)
class GatherPlan:
    """Which texels of a TexelSamples are gathered and how the others get the correction.

    gathered: (G,) int64 sample indices gathered at their points.
    interpolated: (I,) int64 sample indices whose reflected light is interpolated.
    corners: (I, 4) int64 positions in `gathered` of each interpolated sample's block
        corners; weights: (I, 4) float64 bilinear weights (rows sum to 1).
    """

    gathered: np.ndarray
    interpolated: np.ndarray
    corners: np.ndarray
    weights: np.ndarray


def _solver_values(solver, samples, index, gather, chunk):
    """(len(index), 3) radiosity_at of the samples `index`, in chunks of `chunk` points."""
    out = np.empty((len(index), 3))
    for i in range(0, len(index), chunk):
        j = min(i + chunk, len(index))
        k = index[i:j]
        out[i:j] = solver.radiosity_at(np.ascontiguousarray(samples.face_id[k]),
                                       np.ascontiguousarray(samples.point[k]), gather=gather)
    return out


# The points of a block (offsets in units of half its size) that gather_plan reads: its
# four corners, then its centre and the midpoints of its edges, each with the corners whose
# mean is its bilinear value.
_CORNERS = ((0, 0), (2, 0), (0, 2), (2, 2))
_TESTS = (((1, 1), (0, 1, 2, 3)), ((1, 0), (0, 1)), ((0, 1), (0, 2)), ((2, 1), (1, 3)),
          ((1, 2), (2, 3)))


def _block_points(samples, index_of, index, block):
    """(len(index), 9) sample indices of the corners and test points (_CORNERS, _TESTS) of
    the block of size `block` holding each sample of `index` (-1 where that texel is no
    sample of the sample's face), and the samples' (column, row) offsets in their block."""
    width, height = samples.width, samples.height
    col, row = samples.texel[index] % width, samples.texel[index] // width
    dc, dr = col % block, row % block
    offsets = list(_CORNERS) + [t[0] for t in _TESTS]
    points = np.full((len(index), len(offsets)), -1, np.int64)
    half = block // 2
    for k, (oc, orow) in enumerate(offsets):
        c, r = col - dc + oc * half, row - dr + orow * half
        inside = (c < width) & (r < height)
        points[inside, k] = index_of[r[inside] * width + c[inside]]
    face = samples.face_id[index]
    other = (points >= 0) & (samples.face_id[np.maximum(points, 0)] != face[:, None])
    points[other] = -1
    return points, dc, dr


def gather_plan(solver, samples, block=GATHER_BLOCK, tolerance=GATHER_TOLERANCE, chunk=1 << 20,
                gather=None):
    """(GatherPlan, (G, 3) gathered radiance, (N, 3) emission) for the samples, by the
    adaptive scheme above from blocks of `block` texels (a power of two; 1 gathers every
    texel). gather(index) -> (len(index), 3) gives the radiance of the samples `index`
    (default: radiosity_at with gather=True, in chunks of `chunk` points); it is called once
    per level, with samples it was not given before."""
    if block < 1 or block & (block - 1):
        raise ValueError(f"gather block must be a power of two >= 1, got {block}")
    if gather is None:
        def gather(index):
            return _solver_values(solver, samples, index, True, chunk)
    n = len(samples.texel)
    emission = solver.emission_at(np.ascontiguousarray(samples.face_id),
                                  np.ascontiguousarray(samples.point))
    index_of = np.full(samples.width * samples.height, -1, np.int64)
    index_of[samples.texel] = np.arange(n)
    values = np.zeros((n, 3))
    done = np.zeros(n, bool)  # gathered
    open_ = np.arange(n)  # neither gathered nor interpolated yet
    parts = []  # (samples, corner sample indices, weights) per level
    size = block
    while size >= 2 and len(open_):
        points, dc, dr = _block_points(samples, index_of, open_, size)
        # A sample that is a corner of its block is one of the corners to gather.
        at_corner = (dc == 0) & (dr == 0)
        whole = np.all(points >= 0, axis=1) & ~at_corner
        need = np.unique(np.concatenate([points[whole].ravel(), open_[at_corner]]))
        need = need[~done[need]]
        values[need] = gather(need)
        done[need] = True
        cand = np.flatnonzero(whole)
        reflected = values[points[cand]] - emission[points[cand]]  # (C, 9, 3)
        level = np.abs(values[points[cand, :4]]).mean(axis=1).max(axis=1)
        # Each test point against the bilinear value of the corners there: the curvature
        # and the edges that interpolation would miss.
        miss = np.zeros(len(cand))
        for k, (_, of) in enumerate(_TESTS):
            guess = reflected[:, list(of)].mean(axis=1)
            miss = np.maximum(miss, np.abs(reflected[:, 4 + k] - guess).max(axis=1))
        take = cand[miss <= tolerance * level]
        a = (dc[take] / size)[:, None]
        b = (dr[take] / size)[:, None]
        parts.append((open_[take], points[take, :4],
                      np.hstack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b])))
        left = np.ones(len(open_), bool)
        left[take] = False
        open_ = open_[left]
        open_ = open_[~done[open_]]
        size //= 2
    values[open_] = gather(open_)
    done[open_] = True
    gathered = np.flatnonzero(done)
    position = np.full(n, -1, np.int64)
    position[gathered] = np.arange(len(gathered))
    # A sample interpolated at one level may be a corner of a finer level's block, and then
    # gathered: it keeps its gathered value.
    parts = [tuple(a[~done[p[0]]] for a in p) for p in parts]
    if parts:
        interpolated = np.concatenate([p[0] for p in parts])
        corners = position[np.concatenate([p[1] for p in parts])]
        weights = np.concatenate([p[2] for p in parts])
    else:
        interpolated = np.zeros(0, np.int64)
        corners, weights = np.zeros((0, 4), np.int64), np.zeros((0, 4))
    plan = GatherPlan(gathered, interpolated, corners, weights)
    return plan, values[gathered], emission


def plan_values(plan, gathered_values, emission):
    """(N, 3) radiance of every sample: the gathered ones as gathered, the others their
    emission plus the reflected light of their block's corners, interpolated."""
    out = emission.copy()
    out[plan.gathered] = gathered_values
    reflected = gathered_values - emission[plan.gathered]
    out[plan.interpolated] += np.einsum("ik,ikc->ic", plan.weights, reflected[plan.corners])
    return out


class PreparedLightmap:
    """A lightmap's texel values kept current across light updates (sequences, previews):
    gather_plan's gathered texels as prepared samples (solver.sample_points, refreshed by a
    sparse product), the others interpolated from them as gather_plan decided when this was
    made. values() equals bake's texels for the solution it was made on (to float rounding)
    and follows the solver's updates after (exact_new_lights, new_light_shapes: as
    solver.sample_points)."""

    def __init__(self, solver, samples, block=GATHER_BLOCK, tolerance=GATHER_TOLERANCE,
                 exact_new_lights=True, new_light_shapes=False):
        self.solver = solver
        self.samples = samples
        self.prepared = []  # (sample indices, SamplePoints) per gather_plan level

        def gather(index):
            points = solver.sample_points(np.ascontiguousarray(samples.face_id[index]),
                                          np.ascontiguousarray(samples.point[index]),
                                          exact_new_lights=exact_new_lights,
                                          new_light_shapes=new_light_shapes)
            self.prepared.append((index, points))
            return points.radiance()

        self.plan, _, _ = gather_plan(solver, samples, block, tolerance, gather=gather)
        # plan.gathered is sorted; the levels' samples come in gather order.
        self._order = np.argsort(np.concatenate([i for i, _ in self.prepared]))

    def refresh(self):
        """Brings the prepared samples to the solver's current solution."""
        for _, points in self.prepared:
            points.radiance()

    def values(self):
        """(N, 3) radiance of the samples for the solver's current solution."""
        gathered = np.concatenate([p.radiance() for _, p in self.prepared])[self._order]
        emission = self.solver.emission_at(np.ascontiguousarray(self.samples.face_id),
                                           np.ascontiguousarray(self.samples.point))
        return plan_values(self.plan, gathered, emission)


def bake(solver, samples, width=None, height=None, chunk=1 << 20, gather=True,
         block=GATHER_BLOCK):
    """Reads the solver at every sample: (height, width, 3) float32 linear radiance image
    (W sr^-1 m^-2, emission included); texels without a sample are 0.

    solver: a solved _hirad.Solver (or anything with radiosity_at(face_ids (K,), points
        (K, 3), gather=...) -> (K, 3)). samples: TexelSamples from texel_samples for this
        solver's scene.
    width, height: optional, must match samples.width / samples.height if given.
    chunk: points per radiosity_at call (bounds the temporary memory).
    gather: True: the final gather by `gather_plan` (block: its block size, 1 for every
        texel); False: the smooth reconstruction.
    Row 0 of the image is v = 0 (Blender's image.pixels order).
    """
    for name, n, want in (("width", width, samples.width), ("height", height, samples.height)):
        if n is not None and n != want:
            raise ValueError(f"bake {name} {n} does not match the samples' {name} {want}")
    if chunk < 1:
        raise ValueError(f"bake chunk must be >= 1, got {chunk}")
    image = np.zeros((samples.height * samples.width, 3), np.float32)
    if gather:
        values = plan_values(*gather_plan(solver, samples, block, chunk=chunk))
    else:
        values = _solver_values(solver, samples, np.arange(len(samples.texel)), False, chunk)
    image[samples.texel] = values
    return image.reshape(samples.height, samples.width, 3)


# ---------------------------------------------------------------------------------------
# Margins

def _box3(a):
    """Sum over each texel's 3 x 3 neighbourhood (zero outside the image) of a (H, W, ...)."""
    p = np.pad(a, ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2))
    r = p[:, :-2] + p[:, 1:-1] + p[:, 2:]
    return r[:-2] + r[1:-1] + r[2:]


def dilate(image, filled_mask, margin_px):
    """Grows the filled texels of a lightmap by margin_px rings, so bilinear filtering and
    mipmaps at UV island borders blend in copies of the island instead of the background.

    image: (H, W) or (H, W, C) float; filled_mask: (H, W) bool; margin_px: int >= 0.
    Each pass gives every unfilled texel with at least one filled texel among its 8
    neighbours the mean of those filled neighbours, then marks it filled. Filled texels are
    never changed (bit-identical). Returns (image, mask): a new image of the same dtype and
    the new (H, W) bool mask.
    """
    image = np.asarray(image)
    mask = np.asarray(filled_mask)
    if image.ndim not in (2, 3):
        raise ValueError(f"dilate image must have shape (H, W) or (H, W, C), got {image.shape}")
    if mask.shape != image.shape[:2] or mask.dtype != bool:
        raise ValueError(
            f"dilate filled_mask must be bool of shape {image.shape[:2]}, got {mask.dtype} "
            f"{mask.shape}"
        )
    if isinstance(margin_px, bool) or not isinstance(margin_px, (int, np.integer)) or margin_px < 0:
        raise ValueError(f"dilate margin_px must be an int >= 0, got {margin_px!r}")
    out = image.copy()
    mask = mask.copy()
    h, w = mask.shape
    flat = out.reshape(h, w, -1)
    for _ in range(margin_px):
        # Unfilled texels hold 0 with weight 0, so the 3 x 3 box sum at an unfilled texel is
        # the sum over its filled 8-neighbours.
        total = _box3(np.where(mask[..., None], flat, 0.0))
        count = _box3(mask.astype(np.float64))
        grow = ~mask & (count > 0)
        if not grow.any():
            break
        flat[grow] = (total[grow] / count[grow][:, None]).astype(flat.dtype)
        mask |= grow
    return out, mask


# ---------------------------------------------------------------------------------------
# Display conversion (IEC 61966-2-1 sRGB transfer function)


def srgb_encode(linear):
    """sRGB transfer function (IEC 61966-2-1): linear [0, 1] -> encoded [0, 1], float64.
    Values outside [0, 1] are clipped first."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def srgb_decode(encoded):
    """Inverse sRGB transfer function (IEC 61966-2-1): encoded [0, 1] -> linear [0, 1]."""
    c = np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))


def to_display_8bit(image, exposure_stops=0.0):
    """Linear radiance (..., 3) or (..., 4) (alpha ignored) -> (..., 4) uint8 sRGB RGBA.

    Each channel is multiplied by 2**exposure_stops, clipped to [0, 1], encoded with the sRGB
    curve and rounded to the nearest of 0..255; alpha is 255. For a Blender byte image
    (sRGB colour space) write `result / 255` to image.pixels.
    """
    image = np.asarray(image, dtype=np.float64)
    if image.ndim < 1 or image.shape[-1] not in (3, 4):
        raise ValueError(f"to_display_8bit image must end in 3 or 4 channels, got {image.shape}")
    if not np.isfinite(exposure_stops):
        raise ValueError(f"to_display_8bit exposure_stops must be finite, got {exposure_stops}")
    rgb = image[..., :3]
    if not np.isfinite(rgb).all():
        raise ValueError("to_display_8bit image holds NaN or inf")
    encoded = srgb_encode(rgb * 2.0**exposure_stops)
    out = np.full(rgb.shape[:-1] + (4,), 255, np.uint8)
    out[..., :3] = np.rint(encoded * 255.0).astype(np.uint8)
    return out


def from_display_8bit(pixels, exposure_stops=0.0):
    """Inverse of to_display_8bit: (..., 3 or 4) uint8 sRGB -> (..., 3) float64 linear
    radiance (divided by 2**exposure_stops). Exact up to the 8-bit quantisation."""
    pixels = np.asarray(pixels)
    if pixels.ndim < 1 or pixels.shape[-1] not in (3, 4):
        raise ValueError(
            f"from_display_8bit pixels must end in 3 or 4 channels, got {pixels.shape}"
        )
    return srgb_decode(pixels[..., :3] / 255.0) / 2.0**exposure_stops


def to_rgba_float(image, alpha=1.0):
    """(H, W, 3) linear radiance -> (H, W, 4) float32 RGBA, for a float image's
    pixels.foreach_set(result.ravel()) (row 0 = bottom, as image.pixels)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"to_rgba_float image must have shape (H, W, 3), got {image.shape}")
    out = np.empty(image.shape[:2] + (4,), np.float32)
    out[..., :3] = image
    out[..., 3] = alpha
    return out


# ---------------------------------------------------------------------------------------
# Resolution


def surface_area(world):
    """Total area (scene units^2) of triangles world (T, 3, 3)."""
    world = np.asarray(world, dtype=np.float64)
    if world.ndim != 3 or world.shape[1:] != (3, 3):
        raise ValueError(f"surface_area world must have shape (T, 3, 3), got {world.shape}")
    c = np.cross(world[:, 1] - world[:, 0], world[:, 2] - world[:, 0])
    return 0.5 * float(np.linalg.norm(c, axis=1).sum())


def lightmap_size(area, texels_per_unit, power_of_two=True, fill=1.0, min_size=16,
                  max_size=4096):
    """Side length (texels) of a square lightmap for a surface of `area` scene units^2 at
    `texels_per_unit` texels per scene unit of length.

    fill in (0, 1]: the fraction of the map the UV islands cover (Lightmap Pack leaves gaps
    and margins; e.g. 0.6), so the map holds area * texels_per_unit**2 / fill texels.
    With power_of_two the side is rounded up to a power of two (the density is at least the
    one asked for), else rounded up to an integer; then clamped to [min_size, max_size].
    """
    for name, x in (("area", area), ("texels_per_unit", texels_per_unit)):
        if not np.isfinite(x) or x < 0:
            raise ValueError(f"lightmap_size {name} must be finite and >= 0, got {x}")
    if not 0 < fill <= 1:
        raise ValueError(f"lightmap_size fill must be in (0, 1], got {fill}")
    if not 1 <= min_size <= max_size:
        raise ValueError(f"lightmap_size needs 1 <= min_size <= max_size, got {min_size}, "
                         f"{max_size}")
    side = np.sqrt(area / fill) * texels_per_unit
    if side > max_size:
        return int(max_size)
    side = max(int(np.ceil(side - 1e-9)), 1)
    if power_of_two:
        side = 1 << (side - 1).bit_length()
    return int(min(max(side, min_size), max_size))


def bake_lightmap(solver, uv, world, face_id, width, height, margin_px=4, gather="ADAPTIVE"):
    """texel_samples, bake and dilate in one call; gather: one of GATHER_MODES. Returns
    (image (H, W, 3) float32 linear radiance, filled (H, W) bool after dilation, samples
    TexelSamples)."""
    samples = texel_samples(uv, world, face_id, width, height)
    image = bake(solver, samples, **GATHER_MODES[gather])
    image, filled = dilate(image, samples.mask, margin_px)
    return image, filled, samples
