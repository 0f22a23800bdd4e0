"""The reference case end to end; prints one JSON object.

    .venv/bin/python benchmarks/case.py [--ranks 2] [--periods 5.6] [--keep DIR] [--cold]
                                        [--set KEY=VALUE ...]

Runs ``segsim run oscillating_pipe`` (the shipped reference case, ``--set run.periods=...``)
as a user would — a real ``mpiexec`` on ``--ranks`` ranks, the case's own layout
(``coupling.layout = "auto"``: on an even rank count half the ranks the particles, half the
liquid), every output written (metrics every T/20, snapshots, checkpoints, the figures) —
into a temporary directory, with the settled bed from the cache when it is there. Printed:
``wall_s`` (the whole command: launch, bed, run, outputs), ``setup_s`` (the worker's time
before the loop: grid, the bed settled or read from the cache, the model, the first
outputs), ``phase_s`` (seconds by phase, the largest over the ranks: liquid, dem, coupling,
communication — the concurrent layout's waits for the partner rank; inside the phases in the
co-located layout, so 0 there — and output), the ``layout`` and ``time_coupling`` that ran,
``loop_s``, ``steps``, ``periods``, the final segregation index and the bed source.

``--cold`` measures what a newcomer's first run costs: the same command with an empty
numba cache (``NUMBA_CACHE_DIR``) and an empty bed cache (``SEGSIM_CACHE``), both in a
scratch directory removed afterwards, so every kernel is compiled and the bed settled
anew; the caches of the checkout are neither read nor touched.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--periods", type=float, default=5.6)
    ap.add_argument("--keep", default=None, help="write the run here instead of a temp dir")
    ap.add_argument("--cold", action="store_true",
                    help="empty numba and bed caches (a first run on a fresh checkout)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a case override as segsim run takes it, e.g. "
                         "coupling.layout=colocated (repeatable)")
    args = ap.parse_args()
    from solver.io.metrics import read_metrics
    from solver.io.rundir import RunDirectory

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "run"
        cmd = [sys.executable, "-m", "solver.cli", "run", "oscillating_pipe", "--out", str(out),
               "--ranks", str(args.ranks), "--set", f"run.periods={args.periods}",
               *(a for kv in args.set for a in ("--set", kv))]
        env = dict(os.environ)
        if args.cold:   # the ranks inherit the environment through mpiexec
            env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "numba-cache")
            env["SEGSIM_CACHE"] = str(Path(tmp) / "segsim-cache")
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"the reference case failed ({proc.returncode}):\n"
                             f"{proc.stderr[-3000:]}")
        run_dir = RunDirectory(out)
        summary = json.loads(run_dir.summary.read_text())
        metrics = read_metrics(run_dir.metrics)
        cached = re.search(r"settled bed (from the cache|made)", proc.stderr)
        # the figures are drawn by segsim run after the ranks finished
        drawn = re.search(r"figures in .* \(([0-9.]+) s\)", proc.stderr)
        figures_s = float(drawn.group(1)) if drawn else 0.0
        phase = dict(summary["phase_s"])
        phase.setdefault("communication", 0.0)
        phase["output"] = phase.get("output", 0.0) + figures_s
        print(json.dumps({
            "benchmark": "case", "case": "oscillating_pipe", "ranks": args.ranks,
            "cold": args.cold, "overrides": args.set,
            "layout": summary["layout"], "time_coupling": summary["time_coupling"],
            "wall_s": wall,
            "setup_s": summary["wall_time_s"] - summary["loop_time_s"],
            "figures_s": figures_s,
            "bed": cached.group(1) if cached else None, "loop_s": summary["loop_time_s"],
            "phase_s": phase, "steps": summary["steps"], "periods": summary["periods"],
            "n_particles": summary["n_particles"],
            "segregation_index": [float(metrics["segregation_index"][0]),
                                  float(metrics["segregation_index"][-1])],
        }))


if __name__ == "__main__":
    main()
