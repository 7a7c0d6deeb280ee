"""Painted lights, the shared part: the light the solver takes, per-face geometry, exact 2D
polygon clipping.

A painted light becomes one of the solver's dynamic lights (seed paper §3, README "Lights that
appear at run time"): a polygon in a face's plane (`solver.add_light`) or a coverage mask over
the face's UVs (`solver.add_mask_light`), each with an emitted radiance (W sr^-1 m^-2).
`paint.py` makes them from vertex and texture paint, `stencil.py` from stencil meshes, and
`lightsync.py` diffs them against the solver's lights.

Everything here is plain numpy and never imports bpy. Positions are world space in scene
units; 2D coordinates are in a face's plane frame (see `FaceGeometry`).
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

KIND_POLYGON = "polygon"
KIND_MASK = "mask"

# Areas below this fraction of a face's size squared count as zero (the solver's 1e-12 rule
# for zero-area faces, README "Scene rules").
REL_AREA_TOL = 1e-12


@dataclass(eq=False)
class DesiredLight:
    """One light that should be on the solver.

    face:     solver face id (scene-wide, as add_mesh numbers them).
    kind:     "polygon" or "mask".
    emission: (3,) float64 radiance >= 0, W sr^-1 m^-2 (Blender's color x strength).
    polygon:  kind "polygon": (M, 3) float64 world points on the face's plane (scene units).
    mask:     kind "mask": (H, W) float64 coverage in [0, 1]; mask[i, j] covers
              u in [j/W, (j+1)/W], v in [i/H, (i+1)/H] (row 0 is v = 0).
    uvs:      kind "mask": (n, 2) float64, the UV of each corner of the face, corner order.
    source:   where it came from ("vertex", "texture", "stencil"), for messages only.
    """

    face: int
    kind: str
    emission: np.ndarray
    polygon: Optional[np.ndarray] = None
    mask: Optional[np.ndarray] = None
    uvs: Optional[np.ndarray] = None
    source: str = field(default="")

    def __post_init__(self):
        self.face = int(self.face)
        self.emission = np.asarray(self.emission, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(self.emission)) or np.any(self.emission < 0):
            raise ValueError(f"DesiredLight on face {self.face}: emission {self.emission} "
                             "must be finite and >= 0")
        if self.kind == KIND_POLYGON:
            self.polygon = np.ascontiguousarray(self.polygon, dtype=np.float64)
            if self.polygon.ndim != 2 or self.polygon.shape[1] != 3 or len(self.polygon) < 3:
                raise ValueError(f"DesiredLight on face {self.face}: polygon must have shape "
                                 f"(M >= 3, 3), got {self.polygon.shape}")
        elif self.kind == KIND_MASK:
            self.mask = np.ascontiguousarray(self.mask, dtype=np.float64)
            self.uvs = np.ascontiguousarray(self.uvs, dtype=np.float64)
            if self.mask.ndim != 2 or min(self.mask.shape) < 1:
                raise ValueError(f"DesiredLight on face {self.face}: mask must have shape "
                                 f"(H, W), got {self.mask.shape}")
            if self.uvs.ndim != 2 or self.uvs.shape[1] != 2 or len(self.uvs) < 3:
                raise ValueError(f"DesiredLight on face {self.face}: uvs must have shape "
                                 f"(n >= 3, 2), got {self.uvs.shape}")
        else:
            raise ValueError(f"DesiredLight on face {self.face}: kind must be "
                             f"'{KIND_POLYGON}' or '{KIND_MASK}', got {self.kind!r}")

    def add_to(self, solver, method):
        """Adds this light to `solver` by `method` ('naive', 'ar', 'fe'); returns its id."""
        if self.kind == KIND_POLYGON:
            return solver.add_light(self.face, self.polygon, self.emission, method=method)
        return solver.add_mask_light(self.face, self.mask, self.uvs, self.emission,
                                     method=method)

    def __repr__(self):
        shape = self.polygon.shape if self.kind == KIND_POLYGON else self.mask.shape
        return (f"DesiredLight(face={self.face}, kind={self.kind!r}, shape={shape}, "
                f"emission={self.emission.tolist()}, source={self.source!r})")


def _int_array(a, name, n=None):
    arr = np.asarray(a)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a 1-D integer array, got shape {arr.shape} dtype "
                         f"{arr.dtype}")
    if n is not None and len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} entries, expected {n}")
    return arr.astype(np.int64)


class FaceGeometry:
    """World geometry of a set of faces, in Blender's loop layout, with per-face planes.

    positions:  (L, 3) float, the world position (scene units) of every loop (face corner),
                e.g. the evaluated mesh's vertices[loops.vertex_index] after the world matrix.
    loop_start: (F,) int, first loop of each face (Blender's polygons.loop_start).
    loop_total: (F,) int >= 3, corner count of each face (polygons.loop_total).
    face_ids:   (F,) int, the solver face id of each face (add_mesh's first id + index);
                default 0..F-1.

    Computed per face (arrays of F rows): centroid (3,) = mean of the corners, normal (3,) =
    unit Newell normal (zeros for a degenerate face), area (scene units^2), size = largest
    corner distance from the centroid, the solver's own plane (README "facePlane" rule: the
    corner mean and the Newell normal); axis_u, axis_v (3,) with axis_u x axis_v = normal:
    the 2D frame of the face's plane, origin at the centroid; bbox_min, bbox_max (3,);
    valid = the face has area above 1e-12 x size^2 (the solver skips the others).
    Corner arrays in face order (concatenated, C = loop_total.sum() rows) are
    `corner_positions` and `corner_loops` (the loop index of each), with face f's corners at
    `first[f]:first[f] + loop_total[f]`.
    """

    def __init__(self, positions, loop_start, loop_total, face_ids=None):
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions must have shape (L, 3), got {positions.shape}")
        loop_start = _int_array(loop_start, "loop_start")
        nf = len(loop_start)
        loop_total = _int_array(loop_total, "loop_total", nf)
        face_ids = np.arange(nf) if face_ids is None else _int_array(face_ids, "face_ids", nf)
        if nf and loop_total.min() < 3:
            f = int(np.argmin(loop_total))
            raise ValueError(f"face {f} (solver face {face_ids[f]}) has {loop_total[f]} corners, "
                             "needs at least 3")
        if nf and (loop_start.min() < 0 or (loop_start + loop_total).max() > len(positions)):
            bad = np.flatnonzero((loop_start < 0) | (loop_start + loop_total > len(positions)))
            f = int(bad[0])
            raise ValueError(f"face {f}: loops [{loop_start[f]}, {loop_start[f] + loop_total[f]})"
                             f" outside the {len(positions)} positions")
        self.positions = positions
        self.loop_start, self.loop_total, self.face_ids = loop_start, loop_total, face_ids
        self.num_faces = nf
        self.first = np.concatenate([[0], np.cumsum(loop_total)[:-1]]).astype(np.int64)
        ncorner = int(loop_total.sum())
        self.corner_face = np.repeat(np.arange(nf), loop_total)
        local = np.arange(ncorner) - np.repeat(self.first, loop_total)
        self.corner_loops = np.repeat(loop_start, loop_total) + local
        self.corner_positions = positions[self.corner_loops]
        if not np.all(np.isfinite(self.corner_positions)):
            c = int(np.flatnonzero(~np.all(np.isfinite(self.corner_positions), axis=1))[0])
            raise ValueError(f"position of loop {self.corner_loops[c]} (face "
                             f"{self.corner_face[c]}) is not finite")
        # The next corner of each corner, around its face.
        self.corner_next = np.where(local + 1 < np.repeat(loop_total, loop_total),
                                    np.arange(ncorner) + 1, np.repeat(self.first, loop_total))
        if nf == 0:
            z = np.zeros((0, 3))
            self.centroid = self.normal = self.axis_u = self.axis_v = z
            self.bbox_min = self.bbox_max = z
            self.area = self.size = np.zeros(0)
            self.valid = np.zeros(0, bool)
            self._triangles = {}
            return
        p = self.corner_positions
        self.centroid = np.add.reduceat(p, self.first, axis=0) / loop_total[:, None]
        d = p - self.centroid[self.corner_face]
        newell = np.add.reduceat(np.cross(d, d[self.corner_next]), self.first, axis=0)
        twice_area = np.linalg.norm(newell, axis=1)
        self.area = 0.5 * twice_area
        self.size = np.maximum.reduceat(np.linalg.norm(d, axis=1), self.first)
        self.valid = self.area > REL_AREA_TOL * self.size**2
        with np.errstate(invalid="ignore", divide="ignore"):
            self.normal = np.where(self.valid[:, None], newell / twice_area[:, None], 0.0)
        # axis_u: normal x (the world axis least aligned with the normal), normalised.
        helper = np.eye(3)[np.argmin(np.abs(self.normal), axis=1)]
        u = np.cross(self.normal, helper)
        un = np.linalg.norm(u, axis=1, keepdims=True)
        self.axis_u = np.where(un > 0, u / np.where(un > 0, un, 1), 0.0)
        self.axis_v = np.cross(self.normal, self.axis_u)
        self.bbox_min = np.minimum.reduceat(p, self.first, axis=0)
        self.bbox_max = np.maximum.reduceat(p, self.first, axis=0)
        self._triangles = {}

    @staticmethod
    def concatenate(parts):
        """One FaceGeometry from several (e.g. one per object): loops and faces appended."""
        parts = list(parts)
        offsets = np.cumsum([0] + [len(g.positions) for g in parts])
        return FaceGeometry(
            np.concatenate([g.positions for g in parts]) if parts else np.zeros((0, 3)),
            np.concatenate([g.loop_start + o for g, o in zip(parts, offsets)]).astype(np.int64)
            if parts else np.zeros(0, np.int64),
            np.concatenate([g.loop_total for g in parts]) if parts else np.zeros(0, np.int64),
            np.concatenate([g.face_ids for g in parts]) if parts else np.zeros(0, np.int64))

    def corner_range(self, f):
        """slice of face f's corners in the corner arrays."""
        return slice(int(self.first[f]), int(self.first[f] + self.loop_total[f]))

    def corners(self, f):
        """(n, 3) world corners of face f, in corner order."""
        return self.corner_positions[self.corner_range(f)]

    def to_plane(self, f, points):
        """(K, 2) coordinates of world points (K, 3) projected onto face f's plane frame."""
        d = np.asarray(points, dtype=np.float64) - self.centroid[f]
        return np.stack([d @ self.axis_u[f], d @ self.axis_v[f]], axis=1)

    def onto_plane(self, f, points):
        """(K, 3) world points projected orthogonally onto face f's plane."""
        points = np.asarray(points, dtype=np.float64)
        off = (points - self.centroid[f]) @ self.normal[f]
        return points - off[:, None] * self.normal[f]

    def triangles(self, f):
        """(n - 2, 3) local corner indices of face f's triangles: the fan (0, k, k + 1) for a
        convex face (as the solver cuts a mask face, and Blender triangulates triangles and
        quads), ear clipping in the face's plane for a concave one."""
        tri = self._triangles.get(f)
        if tri is None:
            tri = triangulate_2d(self.to_plane(f, self.corners(f)))
            self._triangles[f] = tri
        return tri

    @property
    def corner_xy(self):
        """(C, 2) every corner in its face's plane frame (see to_plane), computed once."""
        if getattr(self, "_corner_xy", None) is None:
            d = self.corner_positions - self.centroid[self.corner_face]
            self._corner_xy = np.stack(
                [np.einsum("cd,cd->c", d, self.axis_u[self.corner_face]),
                 np.einsum("cd,cd->c", d, self.axis_v[self.corner_face])], axis=1)
        return self._corner_xy

    @property
    def convex(self):
        """(F,) bool: no corner of the face turns right by more than 1e-12 x size^2 in its
        plane (the fan (0, k, k + 1) then tiles it); computed once."""
        if getattr(self, "_convex", None) is None:
            q = self.corner_xy
            prev = np.empty_like(self.corner_next)
            prev[self.corner_next] = np.arange(len(prev))
            a, c = q[prev], q[self.corner_next]
            turn = (q[:, 0] - a[:, 0]) * (c[:, 1] - q[:, 1]) - (q[:, 1] - a[:, 1]) * (
                c[:, 0] - q[:, 0])
            flat = REL_AREA_TOL * self.size[self.corner_face] ** 2
            self._convex = np.minimum.reduceat(turn + flat, self.first) >= 0 \
                if self.num_faces else np.zeros(0, bool)
        return self._convex

    def triangle_table(self, face_indices):
        """All triangles of the given faces (see triangles): (owner (T,) position in
        face_indices, corners (T, 3) indices into the corner arrays). Convex faces' fans
        are built at once; concave faces are ear-clipped one by one."""
        face_indices = np.asarray(face_indices, dtype=np.int64)
        n = self.loop_total[face_indices] - 2
        owner = np.repeat(np.arange(len(face_indices)), n)
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1
        first = self.first[face_indices][owner]
        corners = np.stack([first, first + k, first + k + 1], axis=1)
        for i in np.flatnonzero(~self.convex[face_indices]):
            f = face_indices[i]
            corners[owner == i] = self.first[f] + self.triangles(f)
        return owner, corners

    def is_strictly_convex(self, f, rel_tol=1e-9):
        """True when every corner of face f turns left by more than rel_tol x size^2 in its
        plane (so the solver, whatever its own tolerance, cuts the face as a fan)."""
        q = self.to_plane(f, self.corners(f))
        return bool(np.all(_turns(q) > rel_tol * self.size[f] ** 2))


# --- 2D polygons ------------------------------------------------------------------------


def _turns(q):
    """(n,) cross products (q[k] - q[k-1]) x (q[k+1] - q[k]) of a 2D polygon (n, 2)."""
    a, c = np.roll(q, 1, axis=0), np.roll(q, -1, axis=0)
    return (q[:, 0] - a[:, 0]) * (c[:, 1] - q[:, 1]) - (q[:, 1] - a[:, 1]) * (c[:, 0] - q[:, 0])


def signed_area_2d(q):
    """Shoelace area of a 2D polygon (n, 2), positive counter-clockwise."""
    q = np.asarray(q, dtype=np.float64)
    d = q - q[0]
    return 0.5 * float(np.sum(d[:-1, 0] * d[1:, 1] - d[1:, 0] * d[:-1, 1]))


def triangulate_2d(q):
    """(n - 2, 3) int triangles of a simple 2D polygon q (n, 2), either winding.

    The fan (0, k, k + 1) when the polygon is convex; otherwise ear clipping (Meisters 1975,
    "Polygons have ears"), which is what the solver does for a concave mask face. Triangles
    keep the polygon's winding. O(n^2), for the few corners of a face.
    """
    q = np.asarray(q, dtype=np.float64)
    n = len(q)
    area = signed_area_2d(q)
    extent = float(np.linalg.norm(q.max(axis=0) - q.min(axis=0))) if n else 0.0
    flat = REL_AREA_TOL * extent**2
    sign = 1.0 if area >= 0 else -1.0
    if n == 3 or np.all(sign * _turns(q) >= -flat):
        return np.stack([np.zeros(n - 2, int), np.arange(1, n - 1), np.arange(2, n)], axis=1)
    idx = list(range(n))
    tris = []

    def cross(a, b, c):
        return sign * ((q[b, 0] - q[a, 0]) * (q[c, 1] - q[a, 1])
                       - (q[b, 1] - q[a, 1]) * (q[c, 0] - q[a, 0]))

    while len(idx) > 3:
        m = len(idx)
        ear = None
        for i in range(m):
            a, b, c = idx[i - 1], idx[i], idx[(i + 1) % m]
            if cross(a, b, c) <= flat:
                continue
            if any(k not in (a, b, c) and cross(a, b, k) >= 0 and cross(b, c, k) >= 0
                   and cross(c, a, k) >= 0 for k in idx):
                continue
            ear = i
            break
        if ear is None:  # rounding left no clean ear: clip the most convex corner
            ear = max(range(m), key=lambda i: cross(idx[i - 1], idx[i], idx[(i + 1) % m]))
        tris.append((idx[ear - 1], idx[ear], idx[(ear + 1) % m]))
        del idx[ear]
    tris.append(tuple(idx))
    return np.array(tris, dtype=int)


def clip_halfplanes(points, counts, normals, offsets):
    """One Sutherland-Hodgman stage (Sutherland and Hodgman 1974) over a batch of polygons.

    Keeps the part of each polygon where normals . p + offsets >= 0.
    points (P, K, 2) float, counts (P,) int (polygon p is points[p, :counts[p]]), normals
    (P, 2) or (2,), offsets (P,) or scalar. Returns (points (P, K', 2), counts (P,)).
    A concave subject against a convex clip region may keep zero-width bridges; its area and
    centroid (below) are still exact.
    """
    pts = np.asarray(points, dtype=np.float64)
    p_count, k_max = pts.shape[:2]
    counts = np.asarray(counts)
    normals = np.broadcast_to(np.asarray(normals, dtype=np.float64), (p_count, 2))
    offsets = np.broadcast_to(np.asarray(offsets, dtype=np.float64), (p_count,))
    k = np.arange(k_max)[None, :]
    valid = k < counts[:, None]
    nxt = np.where(k + 1 < counts[:, None], k + 1, 0)
    q = np.take_along_axis(pts, nxt[..., None], axis=1)
    s = np.einsum("pkd,pd->pk", pts, normals) + offsets[:, None]
    sq = np.take_along_axis(s, nxt, axis=1)
    inside, inside_q = s >= 0, sq >= 0
    keep_p = valid & inside
    keep_x = valid & (inside != inside_q)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(keep_x, s / np.where(keep_x, s - sq, 1.0), 0.0)
    x = pts + t[..., None] * (q - pts)
    out = np.stack([pts, x], axis=2).reshape(p_count, 2 * k_max, 2)
    keep = np.stack([keep_p, keep_x], axis=2).reshape(p_count, 2 * k_max)
    order = np.argsort(~keep, axis=1, kind="stable")
    new_counts = keep.sum(axis=1)
    width = max(int(new_counts.max()) if p_count else 0, 1)
    out = np.take_along_axis(out, order[:, :width, None], axis=1)
    return out, new_counts


def clip_to_triangle(points, counts, tri):
    """Batch polygons (P, K, 2) clipped to one 2D triangle tri (3, 2) or one per polygon
    (P, 3, 2), either winding. Returns (points, counts) like clip_halfplanes."""
    tri = np.asarray(tri, dtype=np.float64)
    if tri.ndim == 2:
        tri = np.broadcast_to(tri, (len(points), 3, 2))
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    orient = np.sign(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        e = b - a
        n = orient[:, None] * np.stack([-e[:, 1], e[:, 0]], axis=1)  # inward for either winding
        points, counts = clip_halfplanes(points, counts, n, -np.einsum("pd,pd->p", n, a))
    return points, counts


def polygon_area_centroid(points, counts):
    """Signed areas (P,) (positive counter-clockwise) and centroids (P, 2) of a batch of 2D
    polygons (P, K, 2) with counts (P,); polygons of under 3 points get area 0 and their
    first point as centroid. Coordinates are taken relative to each first point, so far
    coordinates keep their digits."""
    pts = np.asarray(points, dtype=np.float64)
    k = np.arange(pts.shape[1])[None, :]
    valid = k < counts[:, None]
    origin = pts[:, :1, :]
    d = np.where(valid[..., None], pts - origin, 0.0)
    nxt = np.where(k + 1 < counts[:, None], k + 1, 0)
    dn = np.take_along_axis(d, nxt[..., None], axis=1)
    c = np.where(valid, d[..., 0] * dn[..., 1] - dn[..., 0] * d[..., 1], 0.0)
    area = 0.5 * c.sum(axis=1)
    moment = np.einsum("pk,pkd->pd", c, d + dn) / 6.0
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(np.abs(area)[:, None] > 0, moment / area[:, None], 0.0)
    area = np.where(counts >= 3, area, 0.0)
    return area, centroid + origin[:, 0, :]


def pad_polygons(polys):
    """A list of 2D polygons (n_i, 2) as a batch: points (P, max n, 2), counts (P,)."""
    counts = np.array([len(p) for p in polys], dtype=np.int64)
    out = np.zeros((len(polys), max(int(counts.max()) if len(polys) else 1, 1), 2))
    for i, p in enumerate(polys):
        out[i, :len(p)] = p
    return out, counts
