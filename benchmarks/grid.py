"""Grid benchmark: prints one JSON object.

generation_s
    wall time of ``make_pipe()`` at the default resolution (TFI + elliptic TTM solve to a
    residual drop of 1e-10), numba kernels already compiled (a warm-up call on a small
    grid comes first).
locate_us_per_particle
    per particle, warm-started point location (previous cell from the last step) plus
    trilinear interpolation of one vector node field; particles move a random step of
    0.5 mm per call (≈ a fluid step of a mobile bed); best of ``repeats`` calls.
Also the same with a cold start (no previous cell), for reference.

Run: ``.venv/bin/python benchmarks/grid.py [--particles N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from solver.grid import flat_cells, interpolate_trilinear, locate_points, make_pipe  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=1600)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()

    make_pipe(n_cross=8, n_axial=4, beta=0.9)            # compile / load cache
    t0 = time.perf_counter()
    grid = make_pipe()
    gen = time.perf_counter() - t0

    n = args.particles
    rng = np.random.default_rng(0)
    R = 0.025
    # particles in the lower part of the pipe, like a bed
    r = 0.95 * R * np.sqrt(rng.random(n))
    th = np.pi + np.pi * rng.random(n)
    pts = np.c_[rng.uniform(0, grid.length, n), r * np.cos(th), r * np.sin(th)]
    nodes = grid.nodes
    ni, nj, nk, _ = nodes.shape
    field = np.ascontiguousarray(rng.normal(size=nodes.shape))
    cells = np.empty((n, 3), dtype=np.int64)
    xi = np.empty((n, 3))
    val = np.empty((n, 3))
    cold_prev = np.full(n, -1, dtype=np.int64)

    t0 = time.perf_counter()
    st = locate_points(nodes, pts, cold_prev, grid.length, cells, xi)
    interpolate_trilinear(field, cells, xi, val)
    cold = time.perf_counter() - t0

    best = np.inf
    found = []
    for _ in range(args.repeats):
        prev = flat_cells(cells, nj, nk)
        step = rng.normal(size=pts.shape)
        step *= 5e-4 / np.linalg.norm(step, axis=1)[:, None]
        new = pts + step
        r_new = np.hypot(new[:, 1], new[:, 2])
        keep = r_new < 0.95 * R
        pts[keep] = new[keep]
        t0 = time.perf_counter()
        st = locate_points(nodes, pts, prev, grid.length, cells, xi)
        interpolate_trilinear(field, cells, xi, val)
        best = min(best, time.perf_counter() - t0)
        found.append(float((st == 0).mean()))

    print(json.dumps({
        "generation_s": round(gen, 3),
        "locate_us_per_particle": round(best / n * 1e6, 3),
        "locate_cold_us_per_particle": round(cold / n * 1e6, 3),
        "particles": n,
        "repeats": args.repeats,
        "found_fraction_min": min(found),
        "grid_nodes": list(nodes.shape[:3]),
        "elliptic_refreshes": int(grid.info["residual"].size - 1),
        "elliptic_passes_per_refresh": 4,
        "numba_threads": int(os.environ["NUMBA_NUM_THREADS"]),
    }))


if __name__ == "__main__":
    main()
