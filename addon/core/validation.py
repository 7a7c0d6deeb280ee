"""HiRad against a stored reference: the error measure, and what it needs from the lights.

One measure for every validation state (docs/validation.md): the area-weighted relative L2 of
the reflected radiance B - E over probe points outside the edge band, RGB combined,

    sqrt(sum_p w_p |h_p - c_p|^2 / sum_p w_p |c_p|^2)

(h HiRad, c the reference, w the points' area weights), and each face's reflected power
ratio sum_p w_p h_p / sum_p w_p c_p over its points (RGB summed).

B - E needs the emission at each point: the faces' own plus every painted light's, as the
solver evaluates it (Solver::radiosityAt takes the light's coverage at the point, not the
element's mean): `light_emission_at` evaluates core.lights.DesiredLight lists the same way.
The edge band (`edge_band`) holds the points near an emitter's edge, where a point's emission
jumps and a millimetre of disagreement about the edge's place is a large error in B - E, and
near the edge of the direct sun's patch, where B - E itself jumps.

Blender-free (numpy only) so that pytest checks it without Blender and the Blender tests and
tools/make_validation.py use the same code.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Sequence

import numpy as np

EDGE_BAND = 0.03  # m: points this close to an emitter's edge are left out of the measure
EDGE_SAMPLE_SPACING = 0.005  # m between the samples that stand for an edge
SUN_SOURCE = "sun"  # DesiredLight.source of the direct sun: reflected light, not emission


def relative_l2(values, reference, weight) -> float:
    """sqrt(sum_p w_p |values_p - reference_p|^2 / sum_p w_p |reference_p|^2): values,
    reference (P, 3) radiance; weight (P,) >= 0 (area per point, 0 leaves a point out).
    nan when the weighted reference is zero."""
    values = np.asarray(values, float)
    reference = np.asarray(reference, float)
    w = np.asarray(weight, float)[:, None]
    den = float(np.sum(w * reference**2))
    if not den > 0.0:
        return float("nan")
    return float(np.sqrt(np.sum(w * (values - reference) ** 2) / den))


def face_power_ratios(values, reference, weight, face_id) -> Dict[int, tuple]:
    """{face: (ratio, share)} over the faces that hold weighted points: ratio = sum_p w_p
    values_p / sum_p w_p reference_p over the face's points (RGB summed; nan if the reference
    power is 0), share = the face's part of the total reference power. values, reference
    (P, 3); weight (P,); face_id (P,) int."""
    w = np.asarray(weight, float)
    face_id = np.asarray(face_id, np.int64)
    h = w * np.asarray(values, float).sum(axis=1)
    c = w * np.asarray(reference, float).sum(axis=1)
    faces = np.unique(face_id[w > 0])
    total = float(c.sum())
    out = {}
    for face in faces.tolist():
        on = face_id == face
        ref = float(c[on].sum())
        out[face] = (float(h[on].sum()) / ref if ref > 0 else float("nan"),
                     ref / total if total > 0 else float("nan"))
    return out


@dataclasses.dataclass
class Comparison:
    """HiRad against a reference on one state: rel_l2 (the measure above), power (total
    reflected power ratio), worst_face / worst_ratio (the face whose power ratio is furthest
    from 1 among those with at least `min_share` of the power), ratios {face: (ratio, share)}.
    """

    rel_l2: float
    power: float
    worst_face: int
    worst_ratio: float
    ratios: Dict[int, tuple]

    def __str__(self):
        return (f"Comparison(rel_l2={self.rel_l2:.4f}, power={self.power:.4f}, "
                f"worst_face={self.worst_face}, worst_ratio={self.worst_ratio:.4f})")


def compare(values, reference, weight, face_id, band=None, min_share=0.01) -> Comparison:
    """The measure of this module: values (HiRad) against reference, both (P, 3) reflected
    radiance B - E at the same points; weight (P,) area per point; face_id (P,); band (P,)
    bool points left out (None: none). Faces holding less than `min_share` of the reference
    power (dark faces, where a ratio is mostly noise) are left out of the worst face."""
    w = np.asarray(weight, float)
    if band is not None:
        w = np.where(np.asarray(band, bool), 0.0, w)
    ratios = face_power_ratios(values, reference, w, face_id)
    counted = {f: r for f, (r, share) in ratios.items() if share >= min_share and np.isfinite(r)}
    worst = max(counted, key=lambda f: abs(counted[f] - 1.0)) if counted else -1
    c = float(np.sum(w * np.asarray(reference, float).sum(axis=1)))
    h = float(np.sum(w * np.asarray(values, float).sum(axis=1)))
    return Comparison(relative_l2(values, reference, w), h / c if c > 0 else float("nan"),
                      worst, counted.get(worst, float("nan")), ratios)


# --- the emission at points ---------------------------------------------------------------


def _face_corners(exported, face):
    offsets = exported.corner_offsets
    return exported.vertices[exported.face_indices[offsets[face]:offsets[face + 1]]]


def _plane_frame(corners):
    """(origin (3,), axes (2, 3)): an orthonormal frame in the plane of a polygon (Newell)."""
    normal = np.zeros(3)
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        normal += np.cross(a, b)
    normal /= np.linalg.norm(normal)
    u = corners[1] - corners[0]
    u -= normal * np.dot(u, normal)
    u /= np.linalg.norm(u)
    return corners[0], np.stack([u, np.cross(normal, u)])


def _inside_polygon_2d(points, polygon):
    """(P,) bool, even-odd rule: points (P, 2) inside polygon (M, 2)."""
    inside = np.zeros(len(points), bool)
    x, y = points[:, 0], points[:, 1]
    for (x0, y0), (x1, y1) in zip(polygon, np.roll(polygon, -1, axis=0)):
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < at)
    return inside


def _fan_uvs(corners_2d, uvs, points_2d):
    """(P, 2) UV of points in the plane of a polygon whose corners (n, 2) carry uvs (n, 2),
    affine over each fan triangle (0, k, k + 1), as the solver's mask regions are; a point
    takes the triangle it lies in, or the one it is least outside of."""
    best = np.full(len(points_2d), np.inf)
    out = np.zeros((len(points_2d), 2))
    for k in range(1, len(corners_2d) - 1):
        a, b, c = corners_2d[0], corners_2d[k], corners_2d[k + 1]
        m = np.stack([b - a, c - a], axis=1)
        if abs(np.linalg.det(m)) < 1e-300:
            continue
        st = np.linalg.solve(m, (points_2d - a).T).T
        outside = np.maximum.reduce([-st[:, 0], -st[:, 1], st.sum(axis=1) - 1.0,
                                     np.zeros(len(st))])
        take = outside < best - 1e-12
        uv = uvs[0] + st[:, :1] * (uvs[k] - uvs[0]) + st[:, 1:] * (uvs[k + 1] - uvs[0])
        out[take] = uv[take]
        best[take] = outside[take]
    return out


def light_coverage_at(light, corners, points):
    """(P,) coverage of one DesiredLight at points (P, 3) on its face, whose corners are
    (n, 3) world: a polygon light 1 inside its polygon (0 outside), a mask light its texel
    at the point's UV (floor, clamped to the mask), as the solver's regions evaluate them."""
    origin, axes = _plane_frame(corners)
    xy = (np.asarray(points, float) - origin) @ axes.T
    if light.kind == "polygon":
        return _inside_polygon_2d(xy, (light.polygon - origin) @ axes.T).astype(float)
    uv = _fan_uvs((corners - origin) @ axes.T, light.uvs, xy)
    height, width = light.mask.shape
    col = np.clip(np.floor(uv[:, 0] * width), 0, width - 1).astype(np.int64)
    row = np.clip(np.floor(uv[:, 1] * height), 0, height - 1).astype(np.int64)
    return light.mask[row, col]


def light_emission_at(lights: Sequence, exported, face_id, points, sun=False):
    """(P, 3) the emission of `lights` (DesiredLight list) at points (P, 3) on faces face_id
    (P,) of `exported` (scene_data.ExportedScene): sum over the lights on each point's face
    of coverage x emission. The direct sun's lights (source 'sun') are reflected light, not
    emission, and are left out; with `sun` only they are counted (the direct sun's reflected
    radiance as the solver has it)."""
    face_id = np.asarray(face_id, np.int64)
    points = np.asarray(points, float)
    out = np.zeros((len(points), 3))
    for light in lights:
        if (light.source == SUN_SOURCE) != bool(sun):
            continue
        on = np.flatnonzero(face_id == light.face)
        if len(on) == 0:
            continue
        coverage = light_coverage_at(light, _face_corners(exported, light.face), points[on])
        out[on] += coverage[:, None] * light.emission[None, :]
    return out


# --- the edge band --------------------------------------------------------------------------


def _segment_samples(a, b, spacing):
    """Points every <= spacing along segments a -> b (each (S, 3)), ends included."""
    out = []
    for p, q in zip(a, b):
        n = max(int(np.ceil(np.linalg.norm(q - p) / spacing)), 1)
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        out.append(p + t * (q - p))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _polygon_edge_samples(polygon, spacing):
    polygon = np.asarray(polygon, float)
    return _segment_samples(polygon, np.roll(polygon, -1, axis=0), spacing)


def _mask_edge_samples(light, corners):
    """World points at the centres of the texels on the border of a mask light's support
    (coverage > 0 with a neighbour of 0, or at the mask's border), and the texel size (m)."""
    support = light.mask > 0
    padded = np.pad(support, 1)
    inner = (padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
    rows, cols = np.nonzero(support & ~inner)
    height, width = light.mask.shape
    uv = np.stack([(cols + 0.5) / width, (rows + 0.5) / height], axis=1)
    # uv -> world, affine over the fan triangle that holds the uv.
    best = np.full(len(uv), np.inf)
    world = np.zeros((len(uv), 3))
    texel = 0.0
    for k in range(1, len(corners) - 1):
        a, b, c = light.uvs[0], light.uvs[k], light.uvs[k + 1]
        m = np.stack([b - a, c - a], axis=1)
        if abs(np.linalg.det(m)) < 1e-300:
            continue
        st = np.linalg.solve(m, (uv - a).T).T
        outside = np.maximum.reduce([-st[:, 0], -st[:, 1], st.sum(axis=1) - 1.0,
                                     np.zeros(len(st))])
        take = outside < best - 1e-12
        p = corners[0] + st[:, :1] * (corners[k] - corners[0]) \
            + st[:, 1:] * (corners[k + 1] - corners[0])
        world[take] = p[take]
        best[take] = outside[take]
        jacobian = np.stack([corners[k] - corners[0], corners[k + 1] - corners[0]], axis=1) \
            @ np.linalg.inv(m)  # (3, 2): world per unit of uv
        texel = max(texel, np.linalg.norm(jacobian[:, 0]) / width,
                    np.linalg.norm(jacobian[:, 1]) / height)
    return world, texel


def _min_distance(points, samples, chunk=2048):
    out = np.full(len(points), np.inf)
    if len(samples) == 0:
        return out
    for i in range(0, len(points), chunk):
        d = points[i:i + chunk, None, :] - samples[None, :, :]
        out[i:i + chunk] = np.sqrt(np.min(np.einsum("ijk,ijk->ij", d, d), axis=1))
    return out


def edge_band(exported, lights: Sequence, face_id, points, width=EDGE_BAND,
              spacing=EDGE_SAMPLE_SPACING):
    """(P,) bool: points (P, 3) on faces face_id (P,) within `width` (m) of the edge of an
    emitter: a face of `exported` with emission, a polygon light's polygon, the border of a
    mask light's support (coverage > 0). Points inside a stencil (source 'stencil') are in the
    band too: a renderer that models the stencil as a surface in front of the wall shadows
    the wall there. The sun's lights (masks, source 'sun') make a band alike: the direct sun
    is reflected light, but it jumps at the sunlit patch's edge as an emitter's emission
    does, and HiRad has it per texel of `sun_texel_size` where a renderer has it per point.
    Edges are sampled every `spacing` (mask borders at their texel centres, the band widened
    by a texel)."""
    face_id = np.asarray(face_id, np.int64)
    points = np.asarray(points, float)
    samples = [np.zeros((0, 3))]
    for face in np.flatnonzero(np.asarray(exported.emission).max(axis=1) > 0).tolist():
        samples.append(_polygon_edge_samples(_face_corners(exported, face), spacing))
    band = np.zeros(len(points), bool)
    for light in lights:
        corners = _face_corners(exported, light.face)
        if light.kind == "polygon":
            samples.append(_polygon_edge_samples(light.polygon, spacing))
            if light.source == "stencil":
                on = np.flatnonzero(face_id == light.face)
                band[on] |= light_coverage_at(light, corners, points[on]) > 0
        else:
            world, texel = _mask_edge_samples(light, corners)
            band |= _min_distance(points, world) <= width + texel
    band |= _min_distance(points, np.concatenate(samples)) <= width
    return band
