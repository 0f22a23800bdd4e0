"""Validation figures of the liquid phase: ``python -m solver.validation.fluid_figures [OUTDIR]``.

Writes docs/figures/fluid_womersley_profiles.png, fluid_womersley_convergence.png and
fluid_turbulent_pipe.png (matplotlib, Agg backend) and prints the numbers plotted.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from solver.fluid import analytic
from solver.fluid.solver import FluidConfig, uniform_drive
from solver.validation.fluid import (
    bulk_velocity,
    radial_distance,
    run_turbulent_pipe,
    womersley_error,
)
from solver.validation.problems import BETA, RADIUS, pipe_grid, single_block


def womersley_profiles(alpha: float, n_cross: int, steps_per_period: int = 100,
                       nu: float = 1e-4, amplitude: float = 0.01, phases: int = 8):
    """Radial profiles (vertical radius through the axis) at ``phases`` instants."""
    omega = nu * (alpha / RADIUS) ** 2
    f0 = amplitude * omega
    grid = pipe_grid(n_cross, 4, beta=BETA)
    s = single_block(grid, FluidConfig(nu=nu), uniform_drive(lambda t: f0 * np.cos(omega * t)))
    r = radial_distance(grid)
    u0 = np.zeros((3,) + grid.shape)
    u0[0] = analytic.womersley_velocity(r, 0.0, RADIUS, f0, omega, nu)
    s.set_velocity(u0)
    dt = 2 * np.pi / omega / steps_per_period
    c = n_cross // 2
    out = []
    every = steps_per_period // phases
    for n in range(2 * steps_per_period):
        s.step(dt)
        if n >= steps_per_period and (n + 1 - steps_per_period) % every == 0:
            z = grid.x[2, s.i0, c, :]
            out.append((s.t * omega, z.copy(), s.u[0, s.i0, c, :].copy()))
    return out, f0, omega


def main(outdir: str = "docs/figures") -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    nu = 1e-4
    numbers: dict = {}

    # 1. Womersley profiles
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, alpha in zip(axes, (3.0, 10.0), strict=True):
        prof, f0, omega = womersley_profiles(alpha, 24)
        zz = np.linspace(-RADIUS, RADIUS, 201)
        for k, (ph, z, u) in enumerate(prof):
            col = plt.cm.viridis(k / len(prof))
            ue = analytic.womersley_velocity(np.abs(zz), ph / omega, RADIUS, f0, omega, nu)
            ax.plot(ue * 1e3, zz * 1e3, color=col, lw=1)
            ax.plot(u * 1e3, z * 1e3, "o", color=col, ms=3)
        ax.set_title(f"Womersley alpha = {alpha:g} (24 section cells)")
        ax.set_xlabel("u [mm/s]")
        ax.set_ylabel("z [mm]")
    fig.tight_layout()
    fig.savefig(out / "fluid_womersley_profiles.png", dpi=120)
    plt.close(fig)

    # 2. Womersley convergence
    ns = (8, 12, 16, 24, 32)
    fig, ax = plt.subplots(figsize=(5, 4))
    for alpha in (3.0, 10.0):
        errs = [womersley_error(alpha, n, 100)[0] for n in ns]
        numbers[f"womersley_alpha{alpha:g}"] = dict(zip(map(str, ns), errs, strict=True))
        ax.loglog(ns, errs, "o-", label=f"alpha = {alpha:g}")
    ref = np.array(ns, float)
    ax.loglog(ref, 0.02 * (ref / 16) ** -2, "k--", label="slope -2")
    ax.axhline(0.02, color="r", lw=0.8, ls=":", label="2% limit")
    ax.set_xlabel("section cells n")
    ax.set_ylabel("space-time L2 error")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fluid_womersley_convergence.png", dpi=120)
    plt.close(fig)

    # 3. Turbulent pipe: u+ (y+) and friction factor
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    nu_w = 1.004e-6
    res = []
    for re in (2e4, 1e5):
        s, force, hist = run_turbulent_pipe(re, 32, t_max_relax=10.0, nu=nu_w)   # full size
        ub = bulk_velocity(s)
        u_tau = np.sqrt(force * RADIUS / 2)
        c = s.g.shape[1] // 2
        z = s.g.x[2, s.i0, c, :]
        y = RADIUS - np.abs(z)
        u = s.u[0, s.i0, c, :]
        sel = (y > 0) & (z < 0)
        axes[0].semilogx(y[sel] * u_tau / nu_w, u[sel] / u_tau, "o", ms=4,
                         label=f"k-eps, Re = {ub * 2 * RADIUS / nu_w:.3g}")
        res.append((ub * 2 * RADIUS / nu_w, 2 * force * 2 * RADIUS / ub**2))
    yp = np.logspace(1, 3.5, 50)
    axes[0].semilogx(yp, analytic.log_law(yp), "k-", label="ln(E y+)/kappa")
    axes[0].set_xlabel("y+")
    axes[0].set_ylabel("u+")
    axes[0].legend()
    rr = np.logspace(np.log10(1e4), np.log10(2e5), 50)
    axes[1].loglog(rr, [analytic.colebrook_friction(x) for x in rr], "k-", label="Colebrook")
    axes[1].loglog(rr, analytic.blasius_friction(rr), "k--", label="Blasius")
    axes[1].loglog(*zip(*res, strict=True), "ro", label="k-eps + wall functions")
    axes[1].set_xlabel("Re")
    axes[1].set_ylabel("Darcy f")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(out / "fluid_turbulent_pipe.png", dpi=120)
    plt.close(fig)
    numbers["turbulent"] = [{"Re": a, "f": b, "colebrook": analytic.colebrook_friction(a),
                             "blasius": analytic.blasius_friction(a)} for a, b in res]
    print(json.dumps(numbers, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
