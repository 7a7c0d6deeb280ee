"""bench_prepared: a light appearing, seen at prepared samples (solver.sample_points).

    PYTHONPATH=addon /usr/bin/python3 bench/bench_prepared.py [--points 4000] [--repeat 3]

The seed paper's experiment on the Cornell box (scenes/cornell_box.obj, default settings): a
quadrilateral light of radiance (8, 8, 6) appears on the back wall, then a pentagon on the
right wall. What a user sees is the light at the points it looks at (texels, vertices,
probes), so each method is timed up to those points' new values, final-gathered:

- naive: a fresh solve with the lights (add_light(naive), the last one timed), then a
  gather of the points (radiosity_at, gather=True);
- AR, FE: the update of a solved solver (add_light), then the refresh of the points'
  prepared samples (SamplePoints.radiance(): a sparse product, new links gathered alone).

The points: --points leaf centroids drawn at random (seed 1) from the base solution. Error:
the relative L2 of the reflected light (B minus each point's emission, emission_at) against
naive's gather at the same points, and (naive s+1) naive again with another shadow-ray seed,
the floor two equally valid answers are apart. Prints tables; asserts nothing.
"""

import argparse
import os
import time

import numpy as np

import _hirad

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "scenes", "cornell_box.obj")
LIGHT = (8.0, 8.0, 6.0)
QUAD = np.array([[150.0, 150, 559.2], [420, 120, 559.2], [380, 330, 559.2], [180, 300, 559.2]])
PENTAGON = np.array([[0.0, 120, 100], [0, 100, 300], [0, 260, 380], [0, 330, 250],
                     [0, 220, 90]])


def rel_l2(a, b):
    return float(np.sqrt(((a - b) ** 2).sum() / (b ** 2).sum()))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--points", type=int, default=4000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    scene, info = _hirad.load_obj(SCENE)
    face = {n: scene.mesh_range(i)["first_face"] for i, n in enumerate(info["mesh_names"])}
    steps = [(face["back_wall"], QUAD), (face["right_wall"], PENTAGON)]

    base = _hirad.Solver(scene)
    t = time.perf_counter()
    base.solve()
    solve_seconds = time.perf_counter() - t
    el = base.elements()
    pick = np.random.default_rng(1).choice(np.flatnonzero(el["leaf"]), args.points)
    faces, points = el["face"][pick], el["centroid"][pick]

    def naive_at(step, seed=0):
        """(seconds of the solve + gather, radiance) of naive with the first `step` lights."""
        best, values = float("inf"), None
        for _ in range(1 if seed else args.repeat):
            s = _hirad.Solver(scene, seed=seed)
            for f, polygon in steps[:step - 1]:
                s.add_light(f, polygon, LIGHT, "naive")
            start = time.perf_counter()  # the last light's solve, as bench_dynamic times it
            f, polygon = steps[step - 1]
            s.add_light(f, polygon, LIGHT, "naive")
            values = s.radiosity_at(faces, points, gather=True)
            best = min(best, time.perf_counter() - start)
        return best, values, s

    rows = []
    incremental = {}
    for method in ("ar", "fe"):
        s = _hirad.Solver(scene)
        s.solve()
        t = time.perf_counter()
        prepared = s.sample_points(faces, points)
        prepare_seconds = time.perf_counter() - t
        stats = prepared.stats()
        incremental[method] = (s, prepared, prepare_seconds, stats)
    print(f"Cornell box: {base.stats()['elements']:,} elements, {base.stats()['links']:,} links; "
          f"solve {solve_seconds:.3f} s; {args.points:,} points")
    for method in ("ar", "fe"):
        _, _, seconds, stats = incremental[method]
        print(f"{method.upper()} prepare: {seconds:.3f} s; {stats['bytes_per_sample']:,.0f} bytes "
              f"a sample ({stats['terms'] / stats['samples']:.0f} terms, "
              f"{stats['links'] / stats['samples']:.0f} links)")
    print()
    print(f"{'step':<22} {'method':<8} {'update s':>9} {'points s':>9} {'total s':>9} "
          f"{'speed-up':>9} {'reflected vs naive':>19} {'regathered':>11} {'new links':>10}")
    for step in (1, 2):
        naive_seconds, naive_values, naive_solver = naive_at(step)
        emission = naive_solver.emission_at(faces, points)
        _, other_seed, _ = naive_at(step, seed=1)
        label = "quad appears" if step == 1 else "pentagon appears"
        rows.append((label, "naive", naive_seconds, float("nan"), naive_seconds, 1.0,
                     rel_l2(other_seed - emission, naive_values - emission), "", ""))
        for method in ("ar", "fe"):
            s, prepared, _, _ = incremental[method]
            f, polygon = steps[step - 1]
            t0 = time.perf_counter()
            s.add_light(f, polygon, LIGHT, method)
            t1 = time.perf_counter()
            values = prepared.radiance()
            t2 = time.perf_counter()
            st = prepared.stats()
            rows.append((label, method.upper(), t1 - t0, t2 - t1, t2 - t0,
                         naive_seconds / (t2 - t0),
                         rel_l2(values - emission, naive_values - emission),
                         st["regathered"] + st["relinked"], st["links_gathered"]))
    for label, method, up, pts, total, speed, err, regathered, links in rows:
        pts_text = "-" if np.isnan(pts) else f"{pts:.4f}"
        print(f"{label:<22} {method + (' s+1' if method == 'naive' else ''):<8} {up:>9.4f} "
              f"{pts_text:>9} {total:>9.4f} {speed:>8.0f}x {err:>18.2%} {regathered!s:>11} "
              f"{links!s:>10}")
    print("\nnaive: solve + gather of the points (its error column: naive with another seed); "
          "AR / FE: update + refresh of the prepared points; 'regathered': points gathered "
          "whole or in part, 'new links': links gathered from the points.")


if __name__ == "__main__":
    main()
