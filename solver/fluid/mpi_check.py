"""Decomposition check: run the fluid on an axially split pipe over MPI ranks.

    mpiexec -n R python -m solver.fluid.mpi_check OUT.npz [--steps 100] [--n-cross 8]
        [--n-axial 16] [--turbulence laminar|k-epsilon]

Each rank owns one axial block (``solver.parallel.halo.MPIAxialExchange``); the flow is
the low-Phi blob case of the continuity validation (a moving 3D liquid-fraction field
with a Poiseuille start, so all three velocity components and the pressure are
non-trivial). Rank 0 writes the gathered velocity, pressure (and k, eps) to OUT.npz.
``run(..., exchange=None)`` runs the same problem serially in-process.
"""

from __future__ import annotations

import argparse

import numpy as np

from .geometry import from_periodic_grid
from .solver import FluidConfig, FluidSolver, uniform_drive

LENGTH = 0.09
RADIUS = 0.025


def run(n_cross: int, n_axial: int, steps: int, turbulence: str = "laminar",
        comm=None) -> dict[str, np.ndarray] | None:
    """Run the check problem; returns the gathered fields (on rank 0 / serially)."""
    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange

    from .validation import BETA, blob_phi

    halo = 3
    pg = make_pipe(diameter=2 * RADIUS, length=LENGTH, n_axial=n_axial, n_cross=n_cross,
                   first_cell=None, beta=BETA)
    if comm is None:
        ex = PeriodicExchange(n_axial, halo)
    else:
        ex = MPIAxialExchange(comm, n_axial, halo)
    grid = from_periodic_grid(pg, halo, ex.i_offset, ex.ni)
    turb = turbulence == "k-epsilon"
    nu = 1.004e-6 if turb else 1e-4
    u_c = 0.5 if turb else 0.01
    force = 4.0 * 1e-4 * 0.01 / RADIUS**2 if not turb else 0.02
    cfg = FluidConfig(nu=nu, turbulence=turbulence, theta=1.0 if turb else 0.5)
    s = FluidSolver(grid, ex, cfg, uniform_drive(lambda t: force))
    r = np.minimum(np.hypot(grid.x[1], grid.x[2]), RADIUS)
    u0 = np.zeros((3,) + grid.shape)
    u0[0] = u_c * (1.0 - (r / RADIUS) ** 2)
    s.set_velocity(u0)
    if turb:
        s.k[:] = 1e-4
        s.eps[:] = 0.09**0.75 * 1e-6 / (0.07 * RADIUS)
    speed = 0.02
    s.set_liquid_fraction(blob_phi(grid, 0.0, speed, LENGTH))
    dt = 0.25 * LENGTH / n_axial / speed
    iters = []
    for _ in range(steps):
        h = min(dt, s.stable_dt())  # CFL limit (a global max: same on every decomposition)
        info = s.step(h, phi_new=blob_phi(grid, s.t + h, speed, LENGTH))
        iters.append(info.pressure_iterations)
    own = slice(s.i0, s.i1)
    out = {
        "u": np.moveaxis(ex.gather(np.ascontiguousarray(np.moveaxis(s.u[:, own], 0, -1))),
                         -1, 0),
        "p": ex.gather(np.ascontiguousarray(s.p[own])),
        "k": ex.gather(np.ascontiguousarray(s.k[own])),
        "eps": ex.gather(np.ascontiguousarray(s.eps[own])),
        "pressure_iterations": np.array(iters, float),
    }
    return out if ex.rank == 0 else None


def bench(n_cross: int, n_axial: int, steps: int, warmup: int, turbulence: str,
          dt: float, comm=None) -> dict | None:
    """Time ``steps`` steps of the reference oscillating pipe flow (after ``warmup``).

    Reference pipe grid of the grid package (``make_pipe`` defaults for the wall
    clustering), water, F(t) = U0 omega cos(omega t) with U0 = 0.15 m/s, T = 0.18 s
    (MODEL.md section 5), Phi = 1. Returns timings on rank 0 / serially.
    """
    import time

    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange

    halo = 3
    pg = make_pipe(n_axial=n_axial, n_cross=n_cross)
    ex = PeriodicExchange(n_axial, halo) if comm is None else MPIAxialExchange(comm, n_axial,
                                                                               halo)
    grid = from_periodic_grid(pg, halo, ex.i_offset, ex.ni)
    omega = 2 * np.pi / 0.18
    u0 = 0.15
    cfg = FluidConfig(turbulence=turbulence, theta=1.0 if turbulence != "laminar" else 0.5)
    s = FluidSolver(grid, ex, cfg, uniform_drive(lambda t: u0 * omega * np.cos(omega * t)))
    if turbulence != "laminar":
        s.k[:] = 1.5 * (0.05 * u0) ** 2
        s.eps[:] = 0.09**0.75 * s.k**1.5 / (0.07 * RADIUS)
    for _ in range(warmup):
        s.step(dt)
    if comm is not None:
        comm.Barrier()
    t0 = time.perf_counter()
    iters = []
    for _ in range(steps):
        iters.append(s.step(dt).pressure_iterations)
    if comm is not None:
        comm.Barrier()
    wall = time.perf_counter() - t0
    nodes = n_axial * (n_cross + 1) ** 2
    res = {"wall_s": wall, "steps": steps, "nodes": nodes,
           "us_per_node_step": wall / steps / nodes * 1e6,
           "pressure_iterations_mean": float(np.mean(iters)), "ranks": ex.size}
    return res if ex.rank == 0 else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m solver.fluid.mpi_check")
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--n-cross", type=int, default=8)
    ap.add_argument("--n-axial", type=int, default=16)
    ap.add_argument("--turbulence", default="laminar")
    ap.add_argument("--bench", action="store_true",
                    help="time the steps instead; OUT is then a JSON file")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--dt", type=float, default=1e-3)
    a = ap.parse_args(argv)
    from solver.parallel.halo import world_comm

    if a.bench:
        import json

        res = bench(a.n_cross, a.n_axial, a.steps, a.warmup, a.turbulence, a.dt, world_comm())
        if res is not None:
            with open(a.out, "w") as fh:
                json.dump(res, fh)
        return 0
    res = run(a.n_cross, a.n_axial, a.steps, a.turbulence, world_comm())
    if res is not None:
        np.savez(a.out, **res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
