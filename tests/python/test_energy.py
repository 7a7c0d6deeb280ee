"""Energy balance in open scenes: emitted power = absorbed power + power that escapes.

In radiance units (reference README, "Units") power is pi * integral of radiance over area;
pi cancels. Per point: B = E + rho * H, with H the irradiance / pi, so H = (B - E) / rho and
the absorbed part is (1 - rho) * H. What escapes is integral B(x) * F(x -> opening) dA, with
F from Lambert's point-to-polygon formula (README, "Point-to-polygon"), computed here in
numpy on a fine grid and B(x) from radiosity_at.
"""

import os

import numpy as np
import pytest

import _hirad
import builders

N = 24  # samples per quad edge


def _balance(scene, solver, rects, openings):
    """rects: list of (origin, u, v, mesh, nu, rho, E); openings: polygons (P, 3), counter-
    clockwise seen from inside (the side the surfaces see). Returns emitted, absorbed,
    escaped powers."""
    emitted = absorbed = escaped = 0.0
    for origin, u, v, mesh, nu, rho, e in rects:
        ids, pts, w = builders.sample_mesh_rect(scene, mesh, origin, u, v, nu, N)
        b = solver.radiosity_at(ids, pts)
        n = builders.rect_normal(u, v)
        area = np.linalg.norm(np.cross(u, v))
        emitted += np.asarray(e) * area
        h = (b - e) / rho
        absorbed += (1 - rho) * (h * w[:, None]).sum(axis=0)
        for poly in openings:
            f = builders.lambert_ff(pts, n, poly)
            escaped += (b * (f * w)[:, None]).sum(axis=0)
    return emitted, absorbed, escaped


def test_open_box():
    # A unit cube open at the top: floor emitting (and reflecting), walls reflecting.
    scene = _hirad.Scene()
    rho = {"floor": 0.3, "left": 0.7, "right": 0.6, "back": 0.5, "front": 0.8}
    em = {"floor": (1.0, 0.5, 2.0), "left": None, "right": None, "back": None, "front": None}
    faces = builders.unit_cube_inward(scene, rho, em, n=2, open_top=True)
    solver = builders.solve(scene)
    rects = [(o, u, v, mesh, 2, rho[k], np.zeros(3) if em[k] is None else np.array(em[k]))
             for k, (o, u, v, mesh) in faces.items()]
    # The opening y = 1, seen from inside (from below): counter-clockwise from below.
    opening = builders.rect_corners((0, 1, 0), (1, 0, 0), (0, 0, 1))
    emitted, absorbed, escaped = _balance(scene, solver, rects, [opening])
    print("open box: emitted", emitted, "absorbed", absorbed, "escaped", escaped,
          "ratio", (absorbed + escaped) / emitted, solver.stats())
    np.testing.assert_allclose(absorbed + escaped, emitted, rtol=0.02)
    # Sanity: a good share escapes, and the walls absorb a good share.
    assert np.all(escaped > 0.2 * emitted) and np.all(absorbed > 0.2 * emitted)


def test_two_parallel_squares():
    # Emitter y = 1 (lit down, rho 0.4) and receiver y = 0 (lit up, rho 0.6), unit squares at
    # distance 1: everything not exchanged between the two escapes. F(x -> other square) is
    # Lambert's formula; the mean over a square is the analytic 0.199825 (README, C-11).
    scene = _hirad.Scene()
    top = ((0, 1, 0), (1, 0, 0), (0, 0, 1))
    bottom = ((0, 0, 0), (0, 0, 1), (1, 0, 0))
    e = np.array([1.0, 1.0, 1.0])
    m_top = builders.add_rect(scene, *top, 0.4, e)
    m_bottom = builders.add_rect(scene, *bottom, 0.6)
    solver = builders.solve(scene)
    rects = [(*top, m_top, 1, 0.4, e), (*bottom, m_bottom, 1, 0.6, np.zeros(3))]
    emitted = absorbed = escaped = 0.0
    for (origin, u, v, mesh, nu, rho, em), other in zip(rects, [bottom, top]):
        ids, pts, w = builders.sample_mesh_rect(scene, mesh, origin, u, v, nu, N)
        b = solver.radiosity_at(ids, pts)
        n = builders.rect_normal(u, v)
        f_other = builders.lambert_ff(pts, n, builders.rect_corners(*other))
        # The sampled mean of F over a square is the analytic value.
        assert (f_other * w).sum() == pytest.approx(0.199825, rel=2e-3)
        emitted += em * 1.0
        absorbed += (1 - rho) * (((b - em) / rho) * w[:, None]).sum(axis=0)
        escaped += (b * ((1 - f_other) * w)[:, None]).sum(axis=0)
    print("two squares: emitted", emitted, "absorbed", absorbed, "escaped", escaped)
    np.testing.assert_allclose(absorbed + escaped, emitted, rtol=0.02)
    # Closed form with uniform radiosities (a 2-patch system with F = 0.199825):
    # B_top = 1 + 0.4 F B_bottom, B_bottom = 0.6 F B_top.
    f = 0.199825
    b_top = 1 / (1 - 0.24 * f * f)
    np.testing.assert_allclose(solver.face_radiosity()[:, 0], [b_top, 0.6 * f * b_top],
                               rtol=0.01)


# --- closed scenes: every watt emitted is absorbed ----------------------------------------

SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")


def leaf_absorbed_over_emitted(solver, face_rho):
    """Power absorbed / power emitted over the solution's leaves (per channel): at each leaf
    H = (B - E) / rho and it absorbs (1 - rho) H A. face_rho (F, 3), every rho > 0. In a
    closed scene where nothing sees the back of a face, exactly 1 (conservation of energy)."""
    el = solver.elements()
    leaf = el["leaf"]
    a, b, e = el["area"][leaf, None], el["radiosity"][leaf], el["emission"][leaf]
    rho = face_rho[el["face"][leaf]]
    return (a * (1 - rho) * (b - e) / rho).sum(axis=0) / (a * e).sum(axis=0)


def cornell_reflectance():
    """(F, 3) Kd of scenes/cornell_box.obj's faces in file order (= scene face ids)."""
    kd, current = {}, None
    with open(os.path.join(SCENES_DIR, "cornell_box.mtl")) as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] == "newmtl":
                current = parts[1]
            elif parts and parts[0] == "Kd":
                kd[current] = [float(x) for x in parts[1:4]]
    rho = []
    with open(os.path.join(SCENES_DIR, "cornell_box.obj")) as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] == "usemtl":
                current = parts[1]
            elif parts and parts[0] == "f":
                rho.append(kd[current])
    return np.array(rho)


def test_closed_cornell_box_absorbs_what_it_emits():
    # The Cornell box closed by a front wall z = 0 of reflectance 0.001, the box's opening
    # (nearly the open box: it absorbs what would escape). Measured at bf_epsilon 3e-3
    # (MEDIUM), absorbed / emitted per channel: 0.981, 0.979, 0.985 while a partly blocked
    # link from a patch with children took its own visibility at every leaf under it
    # (refine.cpp, radiosityCorrelated: the floor's hidden and shadowed parts are dark where
    # its rays are blocked, counted twice); 1.004, 0.998, 0.998 with the leaf's own visibility
    # of the source's light. At 1e-4: 0.992 before, 1.001 after. The empty box (no blocks):
    # 1.012, 1.009, 1.005 before and after (the leaves' transport scales, step 4 of the
    # README's solver, are not conservative).
    scene, _ = _hirad.load_obj(os.path.join(SCENES_DIR, "cornell_box.obj"))
    opening = np.array([[0, 0, 0], [552.8, 0, 0], [556, 548.8, 0], [0, 548.8, 0.0]])
    scene.add_mesh(opening, np.array([4]), np.arange(4), np.full((1, 3), 0.001))
    rho = np.vstack([cornell_reflectance(), np.full((1, 3), 0.001)])
    solver = builders.solve(scene, bf_epsilon=3e-3, visibility_rays=16, tolerance=1e-7)
    ratio = leaf_absorbed_over_emitted(solver, rho)
    print("closed Cornell box: absorbed / emitted", ratio, solver.stats()["leaves"], "leaves")
    np.testing.assert_allclose(ratio, 1.0, atol=0.01)


def test_closed_box_with_a_block_absorbs_what_it_emits():
    # A unit box (rho 0.8, five bounces on average), the middle ninth of its ceiling
    # emitting, a block standing on the floor. Measured at bf_epsilon 3e-3, absorbed /
    # emitted: 0.984 before the leaves' own visibility of radiosityCorrelated links
    # (refine.cpp), 1.000 after.
    scene = _hirad.Scene()
    rho = 0.8
    for name, (o, u, v) in {
        "floor": ((0, 0, 0), (0, 0, 1), (1, 0, 0)),
        "left": ((0, 0, 0), (0, 1, 0), (0, 0, 1)),
        "right": ((1, 0, 0), (0, 0, 1), (0, 1, 0)),
        "back": ((0, 0, 0), (1, 0, 0), (0, 1, 0)),
        "front": ((0, 0, 1), (0, 1, 0), (1, 0, 0)),
    }.items():
        builders.add_rect(scene, o, u, v, rho)
    for i in range(3):
        for j in range(3):
            light = 1.0 if (i, j) == (1, 1) else None
            builders.add_rect(scene, (i / 3, 1, j / 3), (1 / 3, 0, 0), (0, 0, 1 / 3), rho, light)
    lo, hi = np.array([0.2, 0.0, 0.2]), np.array([0.5, 0.4, 0.5])
    dx, dy, dz = (hi - lo) * np.eye(3)
    for origin, u, v in [(lo + dy, dz, dx), (lo, dz, dy), (lo + dx, dy, dz), (lo, dy, dx),
                         (lo + dz, dx, dy)]:
        builders.add_rect(scene, origin, u, v, rho)
    solver = builders.solve(scene, bf_epsilon=3e-3, visibility_rays=16, tolerance=1e-6)
    ratio = leaf_absorbed_over_emitted(solver, np.full((scene.num_faces, 3), rho))[0]
    print(f"closed box with a block: absorbed / emitted {ratio:.4f}")
    assert ratio == pytest.approx(1.0, abs=0.005)
