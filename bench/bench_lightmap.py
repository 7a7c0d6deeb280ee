"""bench_lightmap: seconds to rasterise and sample lightmaps (addon/core/lightmap.py).

    cd /work/wt-addon && PYTHONPATH=addon /usr/bin/python3 bench/bench_lightmap.py

Scene: the Cornell box (scenes/cornell_box.obj), solved once with the default settings.
Each of its 19 quads is cut into n x n sub-quads (two triangles each), all carrying the
quad's face id, and laid out as one UV island per quad in a 5 x 4 atlas (1-texel gaps
shrink each island). The triangles stand in for an object's loop triangles: rasterisation
cost depends on triangle and texel counts, not on the scene's face count (a 100k-face
scene would take minutes to solve, which is not what this measures).

Prints a table; asserts nothing about time.
"""

import os
import sys
import time

import numpy as np

import _hirad
from core import lightmap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def obj_quads(path):
    """(F, 4, 3) corners of the faces of an all-quad OBJ, in file (= scene face id) order."""
    vertices, faces = [], []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
            elif parts and parts[0] == "f":
                faces.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    return np.asarray(vertices)[np.asarray(faces)]


def atlas_triangles(quads, n, size, cols=5):
    """Loop-triangle arrays for quads (F, 4, 3), each cut bilinearly into n x n sub-quads and
    mapped to its own cell of a cols-wide atlas, for a size x size lightmap.
    Returns uv (T, 3, 2), world (T, 3, 3), face_id (T,), T = 2 n^2 F."""
    f = len(quads)
    rows = -(-f // cols)
    cell = np.array([1.0 / cols, 1.0 / rows])
    pad = 1.0 / size
    s = np.linspace(0.0, 1.0, n + 1)
    ss, tt = np.meshgrid(s, s, indexing="ij")
    st = np.stack([ss, tt], axis=-1)  # (n+1, n+1, 2)
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]])  # two CCW triangles
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    idx = np.stack([i.ravel()[:, None] + corners[:, 0], j.ravel()[:, None] + corners[:, 1]])
    tri_st = st[idx[0], idx[1]].reshape(-1, 3, 2)  # (2 n^2, 3, 2)
    uv, world, face_id = [], [], []
    for k, q in enumerate(quads):
        a, b = tri_st[..., 0:1], tri_st[..., 1:2]
        p = (1 - a) * (1 - b) * q[0] + a * (1 - b) * q[1] + a * b * q[2] + (1 - a) * b * q[3]
        origin = np.array([k % cols, k // cols]) * cell + pad
        uv.append(origin + tri_st * (cell - 2 * pad))
        world.append(p)
        face_id.append(np.full(len(p), k))
    return np.concatenate(uv), np.concatenate(world), np.concatenate(face_id)


def main():
    scene, _ = _hirad.load_obj(os.path.join(ROOT, "scenes", "cornell_box.obj"))
    solver = _hirad.Solver(scene)
    solver.solve()
    quads = obj_quads(os.path.join(ROOT, "scenes", "cornell_box.obj"))
    cases = [(10, 1024), (14, 2048), (51, 256), (51, 1024)]
    if "--quick" in sys.argv:
        cases = cases[:1]
    print(f"{'triangles':>10} {'map':>6} {'texels':>10} {'consv.':>8} {'raster s':>9} "
          f"{'sample s':>9} {'dilate4 s':>10} {'8-bit s':>8}")
    for n, size in cases:
        uv, world, face_id = atlas_triangles(quads, n, size)
        t0 = time.perf_counter()
        samples = lightmap.texel_samples(uv, world, face_id, size, size)
        t1 = time.perf_counter()
        image = lightmap.bake(solver, samples)
        t2 = time.perf_counter()
        image, _ = lightmap.dilate(image, samples.mask, 4)
        t3 = time.perf_counter()
        lightmap.to_display_8bit(image, 0.0)
        t4 = time.perf_counter()
        print(f"{len(uv):>10,} {size:>5}² {len(samples.texel):>10,} "
              f"{int(samples.conservative.sum()):>8,} {t1 - t0:>9.3f} {t2 - t1:>9.3f} "
              f"{t3 - t2:>10.3f} {t4 - t3:>8.3f}")


if __name__ == "__main__":
    main()
