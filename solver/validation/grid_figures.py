"""Validation figures of docs/grid.md: ``python -m solver.validation.grid_figures [outdir]``.

Writes docs/figures/grid_section.png (TFI start vs elliptic section), grid_wall_angle.png
(orthogonality along a wall), grid_volume.png (volume error under refinement) and
grid_interface.png (non-matching face interpolation error under refinement).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from solver.grid.interface import FaceInterpolator
from solver.grid.metrics import cell_volumes
from solver.grid.pipe import DIAMETER, LENGTH, make_pipe
from solver.validation.grid import interface_field, wall_angle_deviation


def main(outdir: str = "docs/figures") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(outdir, exist_ok=True)
    tfi = make_pipe(n_axial=1, elliptic=False).nodes[0]
    ell = make_pipe(n_axial=1).nodes[0]
    fig, axs = plt.subplots(1, 2, figsize=(10, 5))
    for ax, sec, title in ((axs[0], tfi, "TFI start"), (axs[1], ell, "elliptic (TTM)")):
        for j in range(sec.shape[0]):
            ax.plot(sec[j, :, 1] * 1e3, sec[j, :, 2] * 1e3, "k-", lw=0.5)
        for k in range(sec.shape[1]):
            ax.plot(sec[:, k, 1] * 1e3, sec[:, k, 2] * 1e3, "k-", lw=0.5)
        ax.set_aspect("equal")
        ax.set_title(f"{title}, 32×32 cells")
        ax.set_xlabel("y [mm]")
        ax.set_ylabel("z [mm]")
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "grid_section.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for sec, lab in ((tfi, "TFI"), (ell, "elliptic")):
        dev = wall_angle_deviation(sec)[0]
        ax.semilogy(np.arange(1, dev.size + 1), np.maximum(dev, 1e-3), "o-", ms=3, label=lab)
    ax.axhline(5.0, color="r", ls="--", label="5°")
    ax.set_xlabel("wall node j (corners at 0 and 32)")
    ax.set_ylabel("deviation from orthogonal [deg]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "grid_wall_angle.png"), dpi=120)
    plt.close(fig)

    exact = np.pi * (0.5 * DIAMETER) ** 2 * LENGTH
    ns = np.array([8, 16, 32, 64])
    errs = [abs(cell_volumes(make_pipe(n_cross=n, n_axial=1, beta=0.9).nodes).sum()
                / exact - 1) for n in ns]
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(ns, errs, "o-", label="|V/πR²L − 1|")
    ax.loglog(ns, errs[0] * (ns / ns[0]) ** -2.0, "k--", label="n⁻²")
    ax.set_xlabel("cells per section side")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "grid_volume.png"), dpi=120)
    plt.close(fig)

    nd = np.array([8, 16, 32])
    e = []
    for n in nd:
        d = make_pipe(n_cross=int(n), n_axial=1, beta=0.9).nodes[0]
        r = make_pipe(n_cross=int(n) * 3 // 2 + 1, n_axial=1, beta=0.9).nodes[0]
        fi = FaceInterpolator(d, r)
        e.append(np.abs(fi(interface_field(d)) - interface_field(r)).max())
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(nd, e, "o-", label="max error at receiver nodes")
    ax.loglog(nd, e[0] * (nd / nd[0]) ** -3.0, "k--", label="n⁻³")
    ax.loglog(nd, e[0] * (nd / nd[0]) ** -4.0, "k:", label="n⁻⁴")
    ax.set_xlabel("donor cells per section side (receiver 1.5 n + 1)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, "grid_interface.png"), dpi=120)
    plt.close(fig)
    print("volume errors", dict(zip(ns.tolist(), errs, strict=True)))
    print("interface errors", dict(zip(nd.tolist(), e, strict=True)))


if __name__ == "__main__":
    main(*sys.argv[1:])
