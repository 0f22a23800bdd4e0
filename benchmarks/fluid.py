"""Benchmark of the liquid phase; prints one JSON object.

    .venv/bin/python benchmarks/fluid.py [--steps 10] [--quick] [--grid benchmark|reference]

- ``us_per_cell_step``: wall time per grid node per step [us] on the reference pipe grid
  (``solver.grid.pipe.make_pipe`` defaults, N_AXIAL x N_CROSS x N_CROSS cells, i.e.
  N_AXIAL x (N_CROSS + 1)^2 nodes, the unknowns of the vertex-centred scheme), k-epsilon
  on, water, oscillating drive of the reference case, dt = 1 ms, one process;
- ``pressure_iterations``: mean BiCGSTAB iterations per pressure solve at the base
  resolution and at twice it in each direction, with a bed-like liquid fraction (Phi from
  0.45 in a bottom layer to 1, with an axial undulation that moves every step, so the
  operator changes each step);
- ``speedup_2_ranks``: time of the same k-epsilon steps on 1 MPI rank over 2 ranks
  (axial blocks), with 1 numba thread per rank;
- ``pressure_iterations_nonmatching``: the same two resolutions' iterations on a pipe of
  two grid blocks with different sections (16 and 24 cells, then 32 and 48; one rank
  each; blob Phi, random right-hand side; ``mpi_check --interface-check``).

``--grid reference`` times the same k-epsilon steps on the reference case's coupling grid
instead (``solver/cases/oscillating_pipe.toml``: 16 axial x 16 section cells, a 2.25 mm
first cell, 4,624 nodes, dt = 0.9 ms): ``ms_per_step_1_rank`` and ``ms_per_step_2_ranks``
beside ``us_per_cell_step``, without the pressure-iteration parts, and the same with the
diffusion solves preconditioned by their diagonal (``diagonal_preconditioner``:
``FluidConfig.diffusion_jacobi_below``, off by default).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def bed_liquid_fraction(grid, t: float) -> np.ndarray:
    """A bed-like liquid fraction: 0.45 below z ~ -R/3, smooth transition, axial wave."""
    x, _, z = grid.x
    r = 0.025
    surface = -r / 3 + 0.002 * np.sin(2 * np.pi * (x - 0.02 * t) / 0.045)
    return 1.0 - 0.55 / (1.0 + np.exp((z - surface) / 0.002))


def pressure_iterations(n_cross: int, n_axial: int, steps: int) -> float:
    """Mean pressure iterations with the moving bed-like Phi (laminar, water)."""
    from solver.fluid.geometry import from_periodic_grid
    from solver.fluid.solver import FluidConfig, FluidSolver, uniform_drive
    from solver.grid.pipe import FIRST_CELL, N_CROSS, make_pipe
    from solver.parallel.halo import PeriodicExchange

    # the refined grid halves the first cell too (same mapping, twice the resolution)
    pg = make_pipe(n_axial=n_axial, n_cross=n_cross, first_cell=FIRST_CELL * N_CROSS / n_cross)
    g = from_periodic_grid(pg, 3)
    omega = 2 * np.pi / 0.18
    s = FluidSolver(g, PeriodicExchange(g.ni, 3), FluidConfig(),
                    uniform_drive(lambda t: 0.15 * omega * np.cos(omega * t)))
    dt = 1e-3
    s.set_liquid_fraction(bed_liquid_fraction(g, 0.0))
    its = []
    for _ in range(steps):
        info = s.step(dt, liquid_fraction_new=bed_liquid_fraction(g, s.t + dt))
        its.append(info.pressure_iterations)
    return float(np.mean(its))


def timed_steps(n_cross: int, n_axial: int, steps: int, dt: float,
                first_cell: float | None = None, jacobi_below: float = 0.0) -> dict[int, dict]:
    """The mpi fluid bench's timings of k-epsilon steps on 1 and 2 ranks."""
    from solver.parallel.launch import run_mpi

    timings = {}
    extra = [] if first_cell is None else ["--first-cell", str(first_cell)]
    extra += ["--jacobi-below", str(jacobi_below)]
    with tempfile.TemporaryDirectory() as tmp:
        for ranks in (1, 2):
            out = Path(tmp) / f"b{ranks}.json"
            run_mpi(["solver.validation.mpi.fluid", str(out), "--bench", "--steps", str(steps),
                     "--n-cross", str(n_cross), "--n-axial", str(n_axial), "--dt", str(dt),
                     "--turbulence", "k-epsilon", *extra], ranks, threads_per_rank=1,
                    timeout=3600)
            timings[ranks] = json.loads(out.read_text())
    return timings


def reference_grid(steps: int) -> int:
    """``--grid reference``: the k-epsilon step on the reference case's coupling grid, with
    the default preconditioners and with the diagonal one for the diffusion solves."""
    from solver.fluid.viscous import JACOBI_BELOW

    n_cross, n_axial, first_cell, dt = 16, 16, 0.00225, 9e-4
    timings = timed_steps(n_cross, n_axial, max(steps, 50), dt, first_cell)
    # the same steps with the diffusion solves preconditioned by their diagonal
    # (FluidConfig.diffusion_jacobi_below, off by default; docs/fluid.md)
    diagonal = timed_steps(n_cross, n_axial, max(steps, 50), dt, first_cell,
                           jacobi_below=JACOBI_BELOW)
    print(json.dumps({
        "grid": {"name": "reference", "n_axial": n_axial, "n_cross": n_cross,
                 "first_cell_m": first_cell, "nodes": timings[1]["nodes"]},
        "turbulence": "k-epsilon", "dt_s": dt, "steps": timings[1]["steps"],
        "us_per_cell_step": timings[1]["us_per_node_step"],
        "ms_per_step_1_rank": 1e3 * timings[1]["wall_s"] / timings[1]["steps"],
        "ms_per_step_2_ranks": 1e3 * timings[2]["wall_s"] / timings[2]["steps"],
        "diagonal_preconditioner": {
            "jacobi_below": JACOBI_BELOW,
            "ms_per_step_1_rank": 1e3 * diagonal[1]["wall_s"] / diagonal[1]["steps"],
            "ms_per_step_2_ranks": 1e3 * diagonal[2]["wall_s"] / diagonal[2]["steps"]}}))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--quick", action="store_true", help="smaller grids (smoke test)")
    ap.add_argument("--grid", choices=("benchmark", "reference"), default="benchmark")
    a = ap.parse_args()
    if a.grid == "reference":
        return reference_grid(a.steps)
    from solver.grid.pipe import N_AXIAL, N_CROSS
    from solver.parallel.launch import run_mpi

    n_cross, n_axial = (12, 24) if a.quick else (N_CROSS, N_AXIAL)
    t0 = time.perf_counter()
    res: dict = {"grid": {"n_axial": n_axial, "n_cross": n_cross,
                          "nodes": n_axial * (n_cross + 1) ** 2},
                 "turbulence": "k-epsilon", "dt_s": 1e-3, "steps": a.steps}
    timings = timed_steps(n_cross, n_axial, a.steps, 1e-3)
    res["us_per_cell_step"] = timings[1]["us_per_node_step"]
    res["wall_s_per_step_1_rank"] = timings[1]["wall_s"] / a.steps
    res["wall_s_per_step_2_ranks"] = timings[2]["wall_s"] / a.steps
    res["speedup_2_ranks"] = timings[1]["wall_s"] / timings[2]["wall_s"]
    res["pressure_iterations_single_phase"] = timings[1]["pressure_iterations_mean"]
    res["pressure_iterations"] = [pressure_iterations(n_cross, n_axial, 5),
                                  pressure_iterations(2 * n_cross, 2 * n_axial, 5)]
    res["pressure_iterations_grids"] = [[n_axial, n_cross], [2 * n_axial, 2 * n_cross]]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "interface.npz"
        cells = (8, 12) if a.quick else (16, 24)
        run_mpi(["solver.validation.mpi.fluid", str(out), "--interface-check", "--n-axial",
                 str(2 * cells[0]), "--nonmatching", f"{cells[0]},{cells[1]}/1,1"], 2,
                timeout=3600)
        res["pressure_iterations_nonmatching"] = np.load(out)["iterations"].tolist()
    res["benchmark_wall_s"] = time.perf_counter() - t0
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
