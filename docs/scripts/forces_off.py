"""What drives the reference case's segregation: the case with each fluid force switched
off in turn; prints one JSON object (the table in docs/reference-case.md).

    .venv/bin/python docs/scripts/forces_off.py [--ranks 2] [--periods 5.6] [--out DIR]

Runs ``segsim run oscillating_pipe`` (seed 1) as shipped and once with each of
``coupling.forces.*`` set false, to ``--periods``, into DIR (default a temporary
directory), without figures. Printed per run: the segregation index at t = 0 and at the
end and its change, the mean heights of S and L and their changes (mm), L's share of the
grains seen from above, the peak Shields number of S and the largest |bed_base_velocity|
(m/s). Every run starts from the same settled bed (the forces act only once the drive
starts), so the differences are the forces'.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FORCES = ("pressure_gradient", "drag", "added_mass", "saffman", "magnus", "torque")


def summarise(out: Path) -> dict:
    from solver.io.metrics import read_metrics

    m = read_metrics(out / "metrics.zarr")
    index, heights = m["segregation_index"], 1e3 * m["mean_height"]
    return {"index_start": float(index[0]), "index_end": float(index[-1]),
            "index_change": float(index[-1] - index[0]),
            "mean_height_mm_start": heights[0].round(3).tolist(),
            "mean_height_mm_end": heights[-1].round(3).tolist(),
            "mean_height_change_mm": (heights[-1] - heights[0]).round(3).tolist(),
            "L_seen_from_above": [float(m["visible_fraction"][0][1]),
                                  float(m["visible_fraction"][-1][1])],
            "peak_shields_S": float(np.nanmax(np.abs(m["shields_number"][:, 0]))),
            "peak_base_velocity_m_s": float(np.nanmax(np.abs(m["bed_base_velocity"])))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--periods", type=float, default=5.6)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="segsim-forces-"))
    results = {}
    for off in (None, *FORCES):
        name = "all forces" if off is None else f"no {off}"
        out = root / (off or "all")
        sets = ["--set", f"run.periods={args.periods}", "--set", "output.figures=false"]
        if off is not None:
            sets += ["--set", f"coupling.forces.{off}=false"]
        cmd = [sys.executable, "-m", "solver.cli", "run", "oscillating_pipe", "--ranks",
               str(args.ranks), "--out", str(out), *sets]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            results[name] = {"exit": proc.returncode, "stderr": proc.stderr[-2000:]}
            continue
        results[name] = summarise(out)
        print(f"{name}: index change {results[name]['index_change']:+.4f}", file=sys.stderr,
              flush=True)
    print(json.dumps({"periods": args.periods, "ranks": args.ranks, "out": str(root),
                      "runs": results}, indent=1))


if __name__ == "__main__":
    main()
