"""Cost as the bed grows: the reference case repeated along the axis; prints one JSON object.

    .venv/bin/python benchmarks/scale.py [--copies 1,4,16] [--ranks 2] [--periods 1.0]
                                         [--largest-ranks 2,4,8] [--keep DIR]
                                         [--set KEY=VALUE ...]

Each run is the shipped reference case (``oscillating_pipe``) with its pipe, axial cells
and every species' count multiplied by the copies N (90 mm → N × 90 mm, 16 → 16 N axial
cells, 1,600 → 1,600 N grains), its bed settled as one reference-sized tile and repeated N
times (``bed.tiles = N``, docs/cli.md), no figures, run by ``segsim run`` through a real
``mpiexec`` on ``--ranks`` ranks for ``--periods`` periods, beds in a scratch cache: each
N's bed is settled in its first run (``setup_s``) and read from the cache in the others.
The largest N runs again on each of ``--largest-ranks`` (more ranks than cores is
oversubscribed: right for the results, not for the timing).

Per run: ``wall_s``, ``setup_s`` (before the loop: the bed settled, the model built),
``loop_s``, ``phase_s`` (the largest over the ranks), ``us_per_particle_step`` (the DEM
phase over grains × DEM steps), ``us_per_node_step`` (the liquid phase over the liquid's
N_AXIAL (N_CROSS + 1)² nodes × liquid steps), ``peak_rss_mb`` (the largest resident set of
any process of the run: one rank), the final segregation index and mean heights. Then
``flat``: the largest over the smallest of the per-step costs on ``--ranks`` ranks (the
target is flat within 25%), ``rss_per_grain_kb`` (the peak's growth per grain a rank
holds, between the smallest and the largest N), and ``rank_spread``: the largest N's final
metrics on each rank count against the first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

# Run in a child so that its peak resident set (every rank's, through mpiexec) is its own.
_MEASURED = """
import json, resource, subprocess, sys
proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)
rss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"rc": proc.returncode, "stderr": proc.stderr[-4000:], "rss_kb": rss_kb}))
"""


def scaled_case(copies: int, periods: float, sets: dict | None = None) -> dict:
    """The reference case's data with its pipe, axial cells and counts times ``copies``,
    and the fields of ``sets`` (dotted keys, as ``--set`` gives them) set."""
    from solver.cases.schema import apply_overrides, read_case_data

    data = read_case_data(resources.files("solver.cases") / "oscillating_pipe.toml")
    geometry = data.setdefault("geometry", {})
    geometry["pipe_length"] = copies * geometry["pipe_length"]
    geometry["n_axial"] = copies * geometry["n_axial"]
    for species in data["species"]:
        species["count"] = copies * species["count"]
    data.setdefault("bed", {})["tiles"] = copies
    data.setdefault("output", {})["figures"] = False
    data["run"]["periods"] = periods
    data["case"]["name"] = f"oscillating_pipe_x{copies}"
    return apply_overrides(data, sets or {})


def run_one(data: dict, ranks: int, work: Path) -> dict:
    """``segsim run`` of ``data`` on ``ranks`` ranks in ``work``: its measured figures."""
    from solver.cases.schema import dump_toml
    from solver.io.metrics import read_metrics
    from solver.io.rundir import RunDirectory

    name = f"{data['case']['name']}_r{ranks}"
    case, out = work / f"{name}.toml", work / name
    case.write_text(dump_toml(data))
    cmd = [sys.executable, "-m", "solver.cli", "run", str(case), "--out", str(out),
           "--ranks", str(ranks)]
    env = dict(os.environ, SEGSIM_CACHE=str(work / "cache"))   # every bed settled anew
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _MEASURED, *cmd], capture_output=True,
                          text=True, env=env)
    wall = time.perf_counter() - t0
    measured = json.loads(proc.stdout.strip().splitlines()[-1]) if proc.stdout.strip() else {}
    if proc.returncode != 0 or measured.get("rc") != 0:
        raise SystemExit(f"{name} failed:\n{measured.get('stderr', proc.stderr)[-3000:]}")
    summary = json.loads(RunDirectory(out).summary.read_text())
    metrics = read_metrics(RunDirectory(out).metrics)
    g = data["geometry"]
    nodes = g["n_axial"] * (g["n_cross"] + 1) ** 2
    loop_time = summary["periods"] * data["drive"]["period"]
    dem_steps = loop_time / summary["dt_dem_s"]
    liquid_steps = loop_time / summary["dt_liquid_s"]
    phase = summary["phase_s"]
    n = summary["n_particles"]
    last = summary["final_metrics"]
    return {
        "copies": data["bed"]["tiles"], "ranks": ranks, "n_particles": n, "nodes": nodes,
        "wall_s": wall, "setup_s": summary["wall_time_s"] - summary["loop_time_s"],
        "loop_s": summary["loop_time_s"], "phase_s": phase,
        "us_per_particle_step": 1e6 * phase["dem"] / (n * dem_steps),
        "us_per_node_step": 1e6 * phase["liquid"] / (nodes * liquid_steps),
        "peak_rss_mb": measured["rss_kb"] / 1024.0,
        "segregation_index": float(metrics["segregation_index"][-1]),
        "mean_height_m": last["mean_height_m"] if last else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--copies", default="1,4,16", help="comma list of N")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--periods", type=float, default=1.0)
    ap.add_argument("--largest-ranks", default="2,4,8",
                    help="comma list of rank counts for the largest N ('' for none)")
    ap.add_argument("--keep", default=None, help="keep the runs here instead of a temp dir")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a case override, e.g. coupling.layout=colocated (repeatable)")
    args = ap.parse_args()
    from solver.cases.overrides import parse_sets

    sets = parse_sets(args.set)
    copies = sorted(int(c) for c in args.copies.split(","))
    more = [int(r) for r in args.largest_ranks.split(",") if r]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        runs = [run_one(scaled_case(c, args.periods, sets), args.ranks, work) for c in copies]
        largest = [next(r for r in runs if r["copies"] == copies[-1])]
        largest += [run_one(scaled_case(copies[-1], args.periods, sets), r, work)
                    for r in more if r != args.ranks]
    first, last = runs[0], runs[-1]

    def spread(key: str) -> float:
        values = [r[key] for r in runs]
        return max(values) / min(values)

    per_rank = (last["n_particles"] - first["n_particles"]) / args.ranks
    base = largest[0]
    print(json.dumps({
        "benchmark": "scale", "case": "oscillating_pipe", "ranks": args.ranks,
        "overrides": args.set,
        "periods": args.periods, "runs": runs + largest[1:],
        "flat": {"us_per_particle_step": spread("us_per_particle_step"),
                 "us_per_node_step": spread("us_per_node_step")},
        "rss_per_grain_kb": (1024.0 * (last["peak_rss_mb"] - first["peak_rss_mb"]) / per_rank
                             if per_rank > 0 else None),
        "rank_spread": [{"ranks": r["ranks"],
                         "segregation_index_diff": r["segregation_index"]
                         - base["segregation_index"],
                         "mean_height_diff_m": {k: v - base["mean_height_m"][k]
                                                for k, v in r["mean_height_m"].items()}}
                        for r in largest[1:]],
    }))


if __name__ == "__main__":
    main()
