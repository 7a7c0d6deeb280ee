"""bench_lightmap: seconds to rasterise and sample lightmaps (addon/core/lightmap.py).

    PYTHONPATH=addon /usr/bin/python3 bench/bench_lightmap.py   (from the repository root)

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
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))
import builders  # noqa: E402  (the test helpers: the Cornell quads, the atlas layout)


def main():
    scene, _ = _hirad.load_obj(os.path.join(ROOT, "scenes", "cornell_box.obj"))
    solver = _hirad.Solver(scene)
    solver.solve()
    quads = builders.obj_quads(os.path.join(ROOT, "scenes", "cornell_box.obj"))
    cases = [(10, 1024), (14, 2048), (51, 256), (51, 1024)]
    if "--quick" in sys.argv:
        cases = cases[:1]
    print(f"{'triangles':>10} {'map':>6} {'texels':>10} {'consv.':>8} {'raster s':>9} "
          f"{'sample s':>9} {'dilate4 s':>10} {'8-bit s':>8}")
    for n, size in cases:
        uv, world, face_id = builders.atlas_triangles(quads, n, size)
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
