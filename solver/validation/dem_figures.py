"""Validation figures of the DEM core: ``python -m solver.validation.dem_figures docs/figures``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def restitution_convergence(out: Path, phases: int = 40) -> Path:
    """Rebound-ratio error against Δt/t_c, S-wall, e = 0.3, 0.6, 0.9 (worst of ``phases``).

    Δt = t_c / N for N = 10 ... 200 and for the non-integer N of the default time step
    (t_c(S-S)/20 is t_c(S-wall)/28.3), with the scheme's predicted in-contact error
    (validation.scheme_rebound_ratio) as lines.
    """
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from solver.validation.dem import collision, scheme_rebound_ratio

    resolutions = np.array([10, 14.1, 20, 28.28, 50, 100, 200])
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for e in (0.3, 0.6, 0.9):
        worst = []
        for n in resolutions:
            errs = [abs(collision(e, "S-wall", n, (k + 0.5) / phases)[0] / e - 1)
                    for k in range(phases)]
            worst.append(max(errs))
        (line,) = ax.loglog(1.0 / resolutions, worst, "o", label=f"e = {e}")
        zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
        w0dt = math.pi / (resolutions * math.sqrt(1 - zeta**2))
        ax.loglog(1.0 / resolutions,
                  [abs(scheme_rebound_ratio(e, h) / e - 1) for h in w0dt], "-", lw=0.8,
                  color=line.get_color())
    ax.axhline(0.01, color="grey", lw=0.8)
    ax.axvline(1 / 28.28, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("Δt / t_c")
    ax.set_ylabel("|e_measured / e - 1|")
    ax.set_title(f"Normal restitution, S-wall (worst of {phases} phases)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "dem_restitution.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "docs/figures")
    out.mkdir(parents=True, exist_ok=True)
    print(restitution_convergence(out))


if __name__ == "__main__":
    main()
