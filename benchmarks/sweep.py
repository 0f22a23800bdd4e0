"""A reduced 2 x 2 x 2 sweep (mix x period x density) on a local cluster; prints JSON.

    .venv/bin/python benchmarks/sweep.py [--cores N] [--periods 0.5] [--keep DIR]

The base is the reference case made small by ``[set]`` (90 grains, an 8 x 12 grid, a
coarse coupling kernel, t/T = ``--periods``): what is measured is the sweep layer — the
graph, the placement, the subprocess per case, the store — around real cases. It runs
from a cold start (no settled beds cached). Printed: ``wall_s`` (``run_sweep`` from the
call to its return, the cluster's start included), ``cases``, ``bed_tasks``,
``case_wall_s`` (the sum of the case runs' own wall times, from their summary.json),
``efficiency`` = case_wall_s / (wall_s x cores), and the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

REDUCED = {"geometry.n_cross": 8, "geometry.n_axial": 12, "geometry.first_cell": 0.004,
           "species[0].count": 60, "species[1].count": 30, "coupling.substeps": 100,
           "coupling.bandwidth": 0.008, "bed.max_time": 0.3, "run.metrics_interval": 0.009,
           "run.snapshot_interval": 0.018, "run.checkpoint_interval": 0.036}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cores", type=int, default=os.cpu_count())
    ap.add_argument("--periods", type=float, default=0.5)
    ap.add_argument("--keep", default=None, help="write the sweep here instead of a temp dir")
    args = ap.parse_args()
    from distributed import Client

    from solver.sweep import local_cluster, parse_sweep, run_sweep

    sweep = parse_sweep({
        "sweep": {"name": "bench", "base": "oscillating_pipe", "ranks": 1},
        "set": {**REDUCED, "run.periods": args.periods},
        "axis": [{"field": "mix.large_fraction", "values": [0.4, 0.6]},
                 {"field": "drive.period", "values": [0.18, 0.09]},
                 {"field": "species[*].density", "values": [1996.4, 2650.0]}]},
        source="benchmarks/sweep.py")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "sweep"
        t0 = time.perf_counter()
        cluster = local_cluster(args.cores)
        with Client(cluster) as client:
            result = run_sweep(sweep, out, client, progress=False)
        wall = time.perf_counter() - t0
        cluster.close()
        if not result.ok:
            raise SystemExit(f"the sweep did not finish: {result.counts}")
        case_wall = sum(r["run_wall_s"] for r in result.results.values())
        print(json.dumps({
            "benchmark": "sweep", "cases": len(sweep.cases), "bed_tasks": result.bed_tasks,
            "wall_s": wall, "case_wall_s": case_wall, "cores": args.cores,
            "efficiency": case_wall / (wall * args.cores), "periods": args.periods}))


if __name__ == "__main__":
    main()
