"""How robust the reference case's trend is: the case with other seeds, drive amplitudes and
a halved liquid step; prints one JSON object and the Markdown rows of the table in
docs/reference-case.md ("How robust the trend is").

    .venv/bin/python docs/scripts/robustness.py [--ranks 2] [--out DIR] [--rows NAME ...]

Runs ``segsim run oscillating_pipe`` (without figures) once per row of ``ROWS`` into
DIR/<row> (default a temporary directory); a row whose DIR/<row> already holds a finished
run is read, not run again. Per run: the segregation index at t = 0 and at the end, the
mean heights of S and L (mm), L's share of the grains seen from above, S's change in the
1 mm bands from 1 to 6 mm and L's above 9 mm (percentage points), and the surface height's
standard deviation along the axis (mm) at t = 0 and at the end.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: The table's rows: name → (seed, U0 m/s, further ``--set`` overrides).
ROWS: dict[str, tuple[int, float, tuple[str, ...]]] = {
    "seed1_u0": (1, 0.0, ()),
    "seed1_u0.15": (1, 0.15, ()),
    "seed1_u0.3": (1, 0.3, ()),
    "seed1": (1, 0.51, ()),
    "seed2": (2, 0.51, ()),
    "seed3": (3, 0.51, ()),
    "seed1_u0.6": (1, 0.6, ()),
    "seed2_u0.6": (2, 0.6, ()),
    "seed1_halfstep": (1, 0.51, ("coupling.substeps=100",)),
}


def band_change(m: dict, species: int, lo: float, hi: float) -> float:
    """The change of ``species``' share (points) in the bands whose centres lie in
    [lo, hi) m, at the run's end against t = 0."""
    bands = (m["band"] >= lo) & (m["band"] < hi)
    return float(np.sum(m["distribution_change"][-1, species, bands]))


def summarise(out: Path) -> dict:
    from solver.io.metrics import read_metrics

    m = read_metrics(out / "metrics.zarr")
    index, heights = m["segregation_index"], 1e3 * m["mean_height"]
    surface = 1e3 * np.nanstd(m["surface_height"], axis=1)
    return {"index": [float(index[0]), float(index[-1])],
            "mean_height_S_mm": [float(heights[0, 0]), float(heights[-1, 0])],
            "mean_height_L_mm": [float(heights[0, -1]), float(heights[-1, -1])],
            "L_seen_from_above": [float(m["visible_fraction"][0, -1]),
                                  float(m["visible_fraction"][-1, -1])],
            "S_1_6mm_points": band_change(m, 0, 0.001, 0.006),
            "L_above_9mm_points": band_change(m, -1, 0.009, 1.0),
            "surface_std_mm": [float(surface[0]), float(surface[-1])]}


def markdown_row(name: str, seed: int, u0: float, r: dict) -> str:
    label = f"{seed}, Δt_f halved" if "halfstep" in name else str(seed)
    pair = "{:.2f} → {:.2f}".format
    top = r["L_seen_from_above"]
    return (f"| {label} | {u0:g} | {r['index'][0]:.3f} → {r['index'][1]:.3f} | "
            f"{pair(*r['mean_height_S_mm'])} | {pair(*r['mean_height_L_mm'])} | "
            f"{100 * top[0]:.1f}% → {100 * top[1]:.1f}% | {r['S_1_6mm_points']:+.1f} | "
            f"{r['L_above_9mm_points']:+.1f} | {pair(*r['surface_std_mm'])} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--rows", nargs="*", default=list(ROWS), choices=list(ROWS))
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="segsim-robustness-"))
    results, lines = {}, []
    for name in args.rows:
        seed, u0, extra = ROWS[name]
        out = root / name
        if not (out / "summary.json").is_file():
            sets = [f"run.seed={seed}", f"drive.u0={u0}", "output.figures=false", *extra]
            cmd = [sys.executable, "-m", "solver.cli", "run", "oscillating_pipe", "--ranks",
                   str(args.ranks), "--out", str(out)]
            for s in sets:
                cmd += ["--set", s]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                results[name] = {"exit": proc.returncode, "stderr": proc.stderr[-2000:]}
                continue
        results[name] = summarise(out)
        lines.append(markdown_row(name, seed, u0, results[name]))
        print(lines[-1], file=sys.stderr, flush=True)
    print(json.dumps({"ranks": args.ranks, "out": str(root), "runs": results,
                      "markdown": lines}, indent=1))


if __name__ == "__main__":
    main()
