"""The bed shear stress of the oscillating flow over the reference bed, held and free,
against Swart's (1974) and Jonsson's wave friction; prints one JSON object (the table in
docs/validation-bed.md, "Wave friction").

    .venv/bin/python docs/scripts/wave_friction.py [--amplitudes 0.4 0.5 0.6]
        [--n-cross 12 24] [--bandwidth B] [--free] [--periods 2] [--ranks 2] [--out DIR]

Each run is ``segsim run oscillating_pipe`` at drive amplitude U0 for ``--periods``
periods, without figures. "Held": the grains made 100 times denser (Sleath number 0.01,
far below the bed's onset of plug flow 0.15, so the bed stands still), with the DEM step
of the reference case (``run.dt``) so that the liquid step stays the reference's (both
fitted alike to the output times). ``--free`` adds
the reference bed itself. ``--n-cross`` lists the section resolutions: 12 is the reference
grid (first node 2.8 mm above the bed's bottom); 24 halves the cells near the bed (its
first cell 1.5 mm). ``--bandwidth`` sets the coupling kernel's b (m; the case's 6 mm by
default; a grid admits b down to half its largest cell diagonal). Printed per run: the
peaks of |bed_shear_stress| (estimate (a): drag and lift on the grains over the bed's plan
area) and |bed_shear_stress_balance| (estimate (b): the liquid's momentum balance above
the bed) in the last period, the bed's largest base velocity, and Swart's and Jonsson's
τ = ½ ρf f_w U0² with k_s = 2.5 d̄ (d̄ the mix's number-mean diameter) and, as a range,
with k_s = 2.5 × 2 mm and 2.5 × 3 mm.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HELD_DENSITY_RATIO = 100.0
REFERENCE_DEM_STEP = 4.65e-6      # s: the reference case's own, kept for the held bed


def run(out: Path, u0: float, n_cross: int, held: bool, periods: float, ranks: int,
        bandwidth: float | None = None) -> dict:
    from solver.io.metrics import read_metrics

    sets = {"drive.u0": u0, "run.periods": periods, "output.figures": "false",
            "geometry.n_cross": n_cross}
    if n_cross != 12:   # halve the first cell with the cells
        sets["geometry.first_cell"] = 0.003 * 12 / n_cross
    if bandwidth is not None:
        sets["coupling.bandwidth"] = bandwidth
    if held:
        sets.update({"species[0].density": 1996.4 * HELD_DENSITY_RATIO,
                     "species[1].density": 1996.4 * HELD_DENSITY_RATIO,
                     "run.dt": REFERENCE_DEM_STEP})
    cmd = [sys.executable, "-m", "solver.cli", "run", "oscillating_pipe", "--ranks", str(ranks),
           "--out", str(out)]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        return {"exit": proc.returncode, "stderr": proc.stderr[-2000:]}
    m = read_metrics(out / "metrics.zarr")
    last = m["t_over_T"] >= periods - 1.0 - 1e-9
    return {"tau_a_peak_Pa": float(np.nanmax(np.abs(m["bed_shear_stress"][last]))),
            "tau_b_peak_Pa": float(np.nanmax(np.abs(m["bed_shear_stress_balance"][last]))),
            "base_velocity_peak_m_s": float(np.nanmax(np.abs(m["bed_base_velocity"][last]))),
            "bed_height_mm": float(1e3 * m["bed_height"][0])}


def laws(u0: float, period: float, d_mean: float, rho_f: float) -> dict:
    from solver.validation import sediment as sed

    a = float(sed.orbital_amplitude(u0, period))
    out = {"A_mm": 1e3 * a, "A_over_ks": a / (2.5 * d_mean)}
    for name, law in (("swart", sed.swart_friction_factor),
                      ("jonsson", sed.jonsson_friction_factor)):
        out[f"{name}_Pa"] = float(sed.wave_shear_stress(u0, law(a, 2.5 * d_mean), rho_f))
        out[f"{name}_range_Pa"] = [float(sed.wave_shear_stress(u0, law(a, 2.5 * d), rho_f))
                                   for d in (0.002, 0.003)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--amplitudes", type=float, nargs="+", default=[0.4, 0.5, 0.6])
    ap.add_argument("--n-cross", type=int, nargs="+", default=[12])
    ap.add_argument("--bandwidth", type=float, default=None, help="kernel bandwidth b (m)")
    ap.add_argument("--free", action="store_true", help="also the reference (free) bed")
    ap.add_argument("--periods", type=float, default=2.0)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="segsim-wave-"))
    d_mean = (1067 * 0.002 + 533 * 0.003) / 1600        # the reference mix, by number
    rows = []
    for n_cross in args.n_cross:
        for u0 in args.amplitudes:
            for held in (True, False) if args.free else (True,):
                name = f"{'held' if held else 'free'}_u{u0:g}_n{n_cross}"
                row = {"bed": "held" if held else "free", "u0": u0, "n_cross": n_cross,
                       "bandwidth": args.bandwidth,
                       **run(root / name, u0, n_cross, held, args.periods, args.ranks,
                             args.bandwidth),
                       **laws(u0, 0.18, d_mean, 998.2)}
                if "tau_b_peak_Pa" in row:
                    row["tau_b_over_swart"] = row["tau_b_peak_Pa"] / row["swart_Pa"]
                rows.append(row)
                print(f"{name}: {json.dumps(row)}", file=sys.stderr, flush=True)
    print(json.dumps({"periods": args.periods, "d_mean_m": d_mean, "out": str(root),
                      "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
