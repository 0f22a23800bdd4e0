"""Validation figures of the DEM core: ``python -m solver.dem.figures docs/figures``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def restitution_convergence(out: Path) -> Path:
    """Rebound-ratio error against Δt/t_c for e = 0.3, 0.6, 0.9 (worst of 5 phases)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from solver.dem.validation import _collision

    resolutions = [10, 20, 50, 100, 200]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for e in (0.3, 0.6, 0.9):
        worst = []
        for n in resolutions:
            errs = [abs(_collision(e, "particle-wall", n, (k + 0.5) / 5)[0] / e - 1)
                    for k in range(5)]
            worst.append(max(errs))
        ax.loglog(1.0 / np.array(resolutions), worst, "o-", label=f"e = {e}")
    h = 1.0 / np.array(resolutions)
    ax.loglog(h, 0.008 * (h / h[1]) ** 2, "k--", lw=0.8, label="slope 2")
    ax.axhline(0.01, color="grey", lw=0.8)
    ax.axvline(1 / 20, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("Δt / t_c")
    ax.set_ylabel("|e_measured / e - 1|")
    ax.set_title("Normal restitution, particle-wall")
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
