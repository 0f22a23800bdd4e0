"""Figures of the bed's validation cases:
``python -m solver.studies.bed_figures RESULTS.jsonl [RESULTS.jsonl ...] [--out DIR]
[--exploratory WAVE.json] [--unfixed LEVELS.json]``.

Each RESULTS.jsonl is what ``segsim validate NAME --json`` printed (one measurement a
line); a figure is drawn for each case found in them, into DIR (default docs/figures),
and the numbers plotted are printed as JSON:

- plug_flow.png (``plug-flow``): the largest velocity of the bed's base during the load
  against the load as a Sleath number, for the coupled runs (the drive's S) and for the
  DEM tilts of the same bed (β of its submerged weight, shown at (1 − n) β, the S that
  loads the bed as much), with the slip threshold, the predicted onset (1 − n) β_c and
  Sleath's 0.3;
- wave_friction.png (``wave-friction``): the held bed's peak stress against the drive
  amplitude, with the band of the four rough-bed laws over the mix's k_s and Swart's law
  at k_s = 2.5 d̄; ``--exploratory`` adds the runs of docs/scripts/wave_friction.py (the
  reference grid and kernel, the free bed);
- threshold.png (``threshold``): q* against θ along each size's ramp, with Wong–Parker's
  and Meyer-Peter–Müller's laws, Soulsby–Whitehouse's θ_c and the model's threshold;
- bedload.png (``bedload``): q* against θ_s at each steady level, with Wong–Parker's law
  and the check's factor-2 band about it, Meyer-Peter–Müller's and the fitted power law;
  the results of a run on a refined grid (another n_cross), given too, as open squares;
  ``--unfixed`` adds the steady levels of a bed without a fixed base.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _save(fig, out: Path, name: str, tight: bool = False) -> None:
    """Write ``fig`` as ``out/name`` (120 dpi; ``tight``: cropped to what is drawn, for a
    legend below the axes) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / name, dpi=120, **({"bbox_inches": "tight"} if tight else {}))
    plt.close(fig)


def variant(params: dict) -> str:
    """What the run's grains saw of the turbulence, as a label ('' for the mean flow only,
    the model without either option)."""
    parts = []
    if params.get("turbulent_dispersion"):
        parts.append("dispersion")
    if params.get("turbulence_pore_limit"):
        parts.append("pore limit")
    return " + ".join(parts)


def plug_flow_figure(results: list[dict], out: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (m,) = [r for r in results if r["params"].get("quantity") == "sleath_onset"]
    p = m["params"]
    solid = 1.0 - p["porosity"]
    tilts = sorted((solid * t["beta"], t["peak_base_velocity"]) for t in p["tilts"])
    runs = sorted((r["sleath"], r["peak_base_velocity"]) for r in p["runs"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.semilogy(*zip(*tilts, strict=True), "s--", color="tab:grey", mfc="none",
                label="DEM only, tilted: (1 − n) β")
    ax.semilogy(*zip(*runs, strict=True), "o-", color="tab:blue",
                label="coupled, oscillating drive: S")
    ax.axhline(p["slip_velocity_m_s"], color="k", lw=0.8, ls=":")
    ax.text(0.44, p["slip_velocity_m_s"] * 1.15, "slip threshold", ha="right", fontsize=8)
    ax.axvline(m["expected"], color="tab:grey", lw=0.8)
    ax.axvline(m["measured"], color="tab:blue", lw=0.8)
    ax.axvline(p["sleath_1999_onset"], color="tab:red", lw=0.8, ls="--",
               label="Sleath (1999), sand: 0.3")
    ax.set_xlabel("load on the bed as a Sleath number  ρf U0 ω / ((ρs − ρf) g)")
    ax.set_ylabel("peak base velocity (m/s)")
    ax.set_title(f"bed fails at S = {m['measured']:.3f} (predicted (1 − n) β_c = "
                 f"{m['expected']:.3f})", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_xlim(0.0, 0.45)
    _save(fig, out, "plug_flow.png")
    return {"tilts_sleath_equivalent": tilts, "runs": runs, "onset": m["measured"],
            "predicted": m["expected"], "porosity": p["porosity"], "beta_c": p["beta_c"]}


def wave_friction_figure(results: list[dict], out: Path, exploratory: dict | None = None
                         ) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from solver.studies.wave_friction import law_stresses

    ms = [r for r in results if r["params"].get("quantity", "").startswith("stress_over")]
    # one set of runs per variant of the model (every measurement of a case carries them)
    variants: dict[str, dict] = {}
    for m in ms:
        variants.setdefault(variant(m["params"]), m["params"])
    p = variants.get("", ms[0]["params"])
    runs = [r for r in p["runs"] if r["n_cross"] == p["n_cross"]]
    u = np.linspace(0.35, 0.65, 31)
    laws = [law_stresses(float(x), p["period_s"], p["diameters_m"], p["d_mean_m"],
                         p["liquid_density"]) for x in u]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    ax.fill_between(u, [w["band_Pa"][0] for w in laws], [w["band_Pa"][1] for w in laws],
                    color="tab:orange", alpha=0.25,
                    label="Swart, Jonsson, Nielsen, Soulsby at k_s = 2.5 × (2–3 mm)")
    ax.plot(u, [w["swart_mean_Pa"] for w in laws], color="tab:orange",
            label="Swart (1974), k_s = 2.5 d̄")
    ax.plot([r["u0"] for r in runs], [r["tau_balance_peak_Pa"] for r in runs], "o-",
            color="tab:blue", label=f"held bed, n_cross {p['n_cross']}, "
            f"b = {1e3 * p['bandwidth_m']:g} mm, the grains seeing the mean flow")
    fine = [r for r in p["runs"] if r["n_cross"] != p["n_cross"]]
    if fine:
        ax.plot([r["u0"] for r in fine], [r["tau_balance_peak_Pa"] for r in fine], "o",
                mfc="none", color="tab:blue",
                label=f"the same, n_cross {fine[0]['n_cross']} (near-bed cells halved)")
    shown: dict[str, list] = {}
    for extra, q in variants.items():
        if not extra:
            continue
        other = [r for r in q["runs"] if r["n_cross"] == q["n_cross"]]
        ax.plot([r["u0"] for r in other], [r["tau_balance_peak_Pa"] for r in other], "s-",
                color="tab:red", label=f"held bed, the same grid and kernel, {extra}")
        finer = [r for r in q["runs"] if r["n_cross"] != q["n_cross"]]
        ax.plot([r["u0"] for r in finer], [r["tau_balance_peak_Pa"] for r in finer], "s",
                mfc="none", color="tab:red")
        shown[extra] = [(r["u0"], r["n_cross"], r["tau_balance_peak_Pa"], r["ratio_to_swart"])
                        for r in q["runs"]]
    if exploratory:
        for bed, style, label in (("held", "s--", "held bed, reference grid and kernel "
                                   "(n_cross 12, b = 6 mm)"),
                                  ("free", "^", "free bed (slides), b = 6 mm")):
            pts = sorted((r["u0"], r["tau_b_peak_Pa"]) for r in exploratory["runs"]
                         if r["bed"] == bed and r["n_cross"] == 12 and not r.get("bandwidth"))
            pts = pts or sorted((r["u0"], r["tau_b_peak_Pa"]) for r in exploratory["runs"]
                                if r["bed"] == bed and not r.get("bandwidth"))
            if pts:
                ax.plot(*zip(*pts, strict=True), style, color="tab:grey", mfc="none",
                        label=label)
                shown[bed] = pts
    ax.set_xlabel("drive amplitude U0 (m/s)")
    ax.set_ylabel("peak bed shear stress τ_b (Pa)")
    ax.set_title(f"oscillating flow over the reference bed (T = {p['period_s']:g} s): "
                 "τ_b from the liquid's momentum balance", fontsize=9)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1)
    ax.set_xlim(0.35, 0.65)
    ax.set_ylim(0.0, None)
    _save(fig, out, "wave_friction.png", tight=True)
    return {"case": [(r["u0"], r["tau_balance_peak_Pa"], r["ratio_to_swart"]) for r in runs],
            "refined": [(r["u0"], r["n_cross"], r["tau_balance_peak_Pa"]) for r in fine],
            "exploratory": {k: v for k, v in shown.items() if k in ("held", "free")},
            "variants": {k: v for k, v in shown.items() if k not in ("held", "free")}}


def threshold_figure(results: list[dict], out: Path) -> dict:
    """q* against θ along each size's ramp (0.5 s window means), with Wong–Parker's and
    Meyer-Peter–Müller's laws, Soulsby–Whitehouse's θ_c and the model's flux threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from solver.studies.threshold import flux_threshold
    from solver.validation import sediment as sed

    ms = [r for r in results if r["params"]["quantity"].startswith("threshold_")]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    theta = np.linspace(0.0, 0.45, 200)
    ax.semilogy(theta, sed.wong_parker_flux(theta), color="k", lw=1.0,
                label="Wong & Parker (2006)")
    ax.semilogy(theta, sed.meyer_peter_muller_flux(theta), color="k", lw=1.0, ls="--",
                label="Meyer-Peter & Müller (1948)")
    shown = {}
    for m in ms:
        p = m["params"]
        extra = variant(p)
        colour = {0.002: "tab:orange", 0.003: "tab:blue"}.get(p["diameter_m"], "tab:green")
        style = "s-" if extra else "o-"
        series = p["series"]
        t, th, q = (np.asarray(series[k], dtype=float) for k in ("time", "theta", "qstar"))
        edges = np.arange(t[0], t[-1] + 1e-12, p["window_s"])
        mean = [(th[(t >= a) & (t < b)].mean(), q[(t >= a) & (t < b)].mean())
                for a, b in zip(edges[:-1], edges[1:], strict=True)]
        x, y = np.array(mean).T
        d_mm = 1e3 * p["diameter_m"]
        ax.semilogy(x[y > 0], y[y > 0], style, ms=3, color=colour,
                    alpha=1.0 if extra else 0.45,
                    label=f"model ({extra or 'mean flow'}), {d_mm:g} mm")
        theta_c, _ = flux_threshold(t, th, q, p["reference_flux"], p["window_s"])
        expected = theta_c / m["measured"]           # the measurement is θ_c / θ_c,SW
        ax.axvline(expected, color=colour, lw=0.8, ls=":")
        ax.axvline(theta_c, color=colour, lw=1.2, alpha=1.0 if extra else 0.45,
                   ls="-" if extra else "--")
        shown[f"{d_mm:g} mm" + (f", {extra}" if extra else "")] = {
            "theta_c": theta_c, "soulsby_whitehouse": expected, "ratio": m["measured"]}
    ax.axhline(1e-3, color="tab:grey", lw=0.8, ls="-.")
    ax.text(0.44, 1.2e-3, "reference flux 1e-3", ha="right", fontsize=8, color="tab:grey")
    ax.set_xlim(0.0, 0.45)
    ax.set_ylim(1e-5, 10.0)
    ax.set_xlabel("Shields number θ (surface stress)")
    ax.set_ylabel("dimensionless bedload flux q*")
    ax.set_title("ramped steady drive, 0.5 s means; dotted: Soulsby–Whitehouse θ_c, "
                 "solid / dashed: the model's", fontsize=8.5)
    ax.legend(fontsize=7, loc="lower right")
    _save(fig, out, "threshold.png")
    return shown


def bedload_figure(results: list[dict], out: Path, unfixed: dict | None = None) -> dict:
    """q* against θ_s at the steady levels of each size (and of a refined grid, if its
    results are given too), with Wong–Parker's law and its factor-2 band, Meyer-Peter–
    Müller's, and the power law fitted to the model's points; ``unfixed``: the steady
    levels of the 7.8 mm bed without a fixed base (docs/data/steady_levels_3mm.json)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from solver.validation import sediment as sed

    runs = {}
    for r in results:
        p = r["params"]
        if p["quantity"].startswith("points_"):
            runs[(p["diameter_m"], p["n_cross"], variant(p))] = p
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    theta = np.geomspace(0.05, 1.0, 200)
    wp = sed.wong_parker_flux(theta)
    lo_c, hi_c = sed.WONG_PARKER[1], 1.0
    ax.fill_between(theta, wp / 2, wp * 2, color="k", alpha=0.08, lw=0,
                    label="Wong & Parker ÷ 2 … × 2 (the check)")
    ax.loglog(theta, wp, color="k", lw=1.0, label="Wong & Parker (2006)")
    ax.loglog(theta, sed.meyer_peter_muller_flux(theta), color="k", lw=1.0, ls="--",
              label="Meyer-Peter & Müller (1948)")
    shown = {}
    coarse = min((k[1] for k in runs), default=0)
    colours = {(0.003, ""): "tab:blue", (0.002, ""): "tab:orange"}
    for (d, n, extra), p in sorted(runs.items()):
        x = np.array([v["theta"] for v in p["levels"]])
        y = np.array([v["qstar"] for v in p["levels"]])
        colour = colours.get((d, extra), "tab:red" if d == 0.003 else "tab:green")
        label = f"model ({extra or 'mean flow'}), {1e3 * d:g} mm, n_cross {n}"
        if n == coarse:
            ax.loglog(x[y > 0], y[y > 0], "o", color=colour, label=label)
            m, a = p["exponent"], p["coefficient"]
            if np.isfinite(m):
                fit = np.geomspace(max(x.min(), lo_c * 1.2), min(x.max(), hi_c), 50)
                ax.loglog(fit, a * (fit - lo_c) ** m, ":", color=colour,
                          label=f"fit {a:.2g} (θ − 0.0495)^{m:.2f}")
        else:
            ax.loglog(x[y > 0], y[y > 0], "s", mfc="none", color=colour,
                      label=f"{1e3 * d:g} mm, cells halved (n_cross {n}): "
                            f"exponent {p['exponent']:.2f}")
        shown[f"{1e3 * d:g} mm, n_cross {n}" + (f", {extra}" if extra else "")] = {
            "theta": x.tolist(), "qstar": y.tolist(), "exponent": p["exponent"],
            "ratio_to_wong_parker": [v["ratio_to_wong_parker"] for v in p["levels"]]}
    if unfixed:
        pts = [(v["theta_s"], v["qstar"]) for v in unfixed["levels"] if v["qstar"] > 0]
        ax.loglog(*zip(*pts, strict=True), "x", color="tab:grey",
                  label="3 mm, 7.8 mm deep, no fixed base (slides from θ ≈ 0.25)")
        shown["no fixed base"] = pts
    lo, hi = next(iter(runs.values()))["theta_range"] if runs else (0.1, 0.8)
    for v in (lo, hi):
        ax.axvline(v, color="tab:grey", lw=0.8, ls="-.")
    ax.set_xlim(0.05, 1.0)
    ax.set_ylim(1e-4, 300.0)   # room above the laws for the legend
    ax.set_xlabel("Shields number θ_s (surface stress)")
    ax.set_ylabel("dimensionless bedload flux q*")
    average = next(iter(runs.values()))["average_s"] if runs else 1.0
    ax.set_title(f"steady levels over a fixed base: means over each level's last "
                 f"{average:g} s", fontsize=9)
    ax.legend(fontsize=6.5, loc="upper left", ncol=2, framealpha=0.7)
    _save(fig, out, "bedload.png")
    return shown


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m solver.studies.bed_figures",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="+", type=Path, help="segsim validate --json output")
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--exploratory", type=Path, default=None,
                    help="docs/data/wave_friction.json (the wave-friction figure's extras)")
    ap.add_argument("--unfixed", type=Path, default=None,
                    help="docs/data/steady_levels_3mm.json (the bedload figure's bed "
                         "without a fixed base)")
    args = ap.parse_args(argv)
    results = [json.loads(line) for path in args.results
               for line in path.read_text().splitlines() if line]
    cases = {r["name"] for r in results}
    printed = {}
    if "plug-flow" in cases:
        printed["plug_flow"] = plug_flow_figure(
            [r for r in results if r["name"] == "plug-flow"], args.out)
    if "wave-friction" in cases:
        extra = json.loads(args.exploratory.read_text()) if args.exploratory else None
        printed["wave_friction"] = wave_friction_figure(
            [r for r in results if r["name"] == "wave-friction"], args.out, extra)
    if "threshold" in cases:
        printed["threshold"] = threshold_figure(
            [r for r in results if r["name"] == "threshold"], args.out)
    if "bedload" in cases:
        extra = json.loads(args.unfixed.read_text()) if args.unfixed else None
        printed["bedload"] = bedload_figure(
            [r for r in results if r["name"] == "bedload"], args.out, extra)
    if not printed:
        print(f"no plug-flow, wave-friction, threshold or bedload measurements in "
              f"{args.results}", file=sys.stderr)
        return 2
    print(json.dumps(printed, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
