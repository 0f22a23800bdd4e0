"""Benchmark of the pressure preconditioner's refresh policy; prints one JSON object.

    .venv/bin/python benchmarks/pressure_refresh.py [--steps 30] [--cells-per-step 0.2]
        [--turbulence k-epsilon] [--flows axial,crossing,streak]
        [--policies every_step,drift,drift_only,iterations_only] [--quick]

The check flow of ``solver.validation.mpi.fluid.blob_solver`` (a Poiseuille start under
a constant drive, k-epsilon by default) on the reference pipe grid (``make_pipe``
defaults: 32 section cells, 48 axial, 52,272 nodes), one process and one numba thread
(``NUMBA_NUM_THREADS`` unless set), a fixed step (half the CFL step of the start, so that
the diffusion preconditioners are reused as in a run), with a liquid fraction from 0.4
to 1 that moves ``--cells-per-step`` cells per step, as particles would:

- ``axial``: the low-Phi blob moving along the axis (the check flow itself);
- ``crossing``: the blob moving along the axis and, as many section cells, upwards (its
  axial mean, which the FFT-mode preconditioner is built from, changes too; the
  prescribed Phi then no longer keeps the discrete liquid volume, which the projected
  right-hand side absorbs: irrelevant for the timing);
- ``streak``: a liquid-poor streak along the whole pipe moving sideways: no axial
  variation, so the fresh preconditioner is exact (1 iteration), the worst case for a
  stale one.

Per flow and policy (``every_step``: ``PressureConfig(refactor_every=1)``, the old
default; ``drift``: ``PressureConfig()``, the drift policy; ``drift_only``,
``iterations_only``: one of its two triggers), over the timed steps (after ``--warmup``
steps): ``pressure_iterations`` (mean per step), ``s_per_step`` (mean wall time of a
fluid step), ``set_s_per_step`` (time in ``PressureSolver.set_liquid_fraction``: operator
assembly, the drift measure and, when refreshed, the factorization), ``solve_s_per_step``
(the BiCGSTAB solve), ``refactorizations``, ``max_residual`` (relative pressure residual)
and, for the drift policies, ``pointwise_refactorizations``: how often a pointwise
measure, max |Phi - Phi_factored| > ``refresh_drift``, would have refactorized instead.

``stale``: on the streak, iterations of a random right-hand side with the preconditioner
of the streak at its start against the streak moved sideways by a fraction of a section
cell, with the drift; the time of one factorization (over the assembly) and of one
BiCGSTAB iteration (the stalest solve's time over its iterations) there, best of three.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

# one numba thread: on the shared 2-core machine a second thread mostly waits for a core
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

FLOWS = ("axial", "crossing", "streak")


def _policies() -> dict:
    from solver.fluid.pressure import PressureConfig

    return {"every_step": lambda: PressureConfig(refactor_every=1),
            "drift": PressureConfig,
            # the two triggers of the drift policy alone
            "drift_only": lambda: PressureConfig(refresh_iterations=None),
            "iterations_only": lambda: PressureConfig(refresh_drift=np.inf)}


def streak_liquid_fraction(grid, yc: float, zc: float = -0.008, depth: float = 0.6,
                           sigma: float = 0.008) -> np.ndarray:
    """A liquid-poor streak along the whole pipe, 1 - depth exp(-r^2 / sigma^2) about
    (yc, zc) [m]: no axial variation, so the fresh FFT-mode preconditioner is exact."""
    _, y, z = grid.x
    return 1.0 - depth * np.exp(-((y - yc) ** 2 + (z - zc) ** 2) / sigma**2)


def _timed(obj, name: str, totals: dict[str, float]) -> None:
    """Wrap the bound method ``obj.name`` to add its wall time to ``totals[name]``."""
    inner = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - t0

    setattr(obj, name, wrapper)


def run_flow(grid, flow: str, configs: dict, turbulence: str, steps: int, warmup: int,
             cells_per_step: float) -> tuple[dict, dict]:
    """Time ``steps`` steps of one flow under each ``PressureConfig`` of ``configs``.

    The policies' solvers are stepped in turn, each step timed on its own, so that a
    change of the machine's load during the run falls on all of them alike. Returns the
    figures per policy name and the flow's set-up (dt [s], the velocity [m/s] of the
    Phi pattern).
    """
    from solver.parallel.halo import PeriodicExchange
    from solver.validation.mpi.fluid import LENGTH, RADIUS, blob_solver
    from solver.validation.problems import blob_liquid_fraction

    solvers = {name: blob_solver(grid, PeriodicExchange(grid.ni, grid.halo), turbulence, cfg)
               for name, cfg in configs.items()}
    dt = 0.5 * next(iter(solvers.values())).stable_dt()
    dx = LENGTH / grid.ni
    dz = 2.0 * RADIUS / (grid.shape[2] - 1)            # mean section cell
    speed = cells_per_step * dx / dt
    rise = cells_per_step * dz / dt if flow == "crossing" else 0.0

    def phi_at(t: float) -> np.ndarray:
        if flow == "streak":     # sideways, across the section, from y = -R / 4
            return streak_liquid_fraction(grid, -0.25 * RADIUS + speed * t * dz / dx)
        # blob_liquid_fraction moves the centre along x itself; the rise is added here
        return blob_liquid_fraction(grid, t, speed, LENGTH, centre=(0.045, 0.0,
                                                                     -0.008 + rise * t))

    rec = {}
    for name, s in solvers.items():
        if flow == "streak":
            s.set_liquid_fraction(phi_at(0.0))    # blob_solver starts from the blob
        for _ in range(warmup):
            s.step(dt, liquid_fraction_new=phi_at(s.t + dt))
        totals = {"set_liquid_fraction": 0.0, "solve": 0.0, "step": 0.0}
        _timed(s.pressure, "set_liquid_fraction", totals)
        _timed(s.pressure, "solve", totals)
        rec[name] = {"totals": totals, "n0": s.pressure.n_factorizations, "iters": [],
                     "resid": [], "pointwise": 0,
                     "pw_ref": s.pressure.factored_liquid_fraction.copy()}
    own = slice(grid.halo, grid.halo + grid.ni)
    for _ in range(steps):
        for name, s in solvers.items():
            r = rec[name]
            t0 = time.perf_counter()
            info = s.step(dt, liquid_fraction_new=phi_at(s.t + dt))
            r["totals"]["step"] += time.perf_counter() - t0
            r["iters"].append(info.pressure_iterations)
            r["resid"].append(info.pressure_residual)
            # bookkeeping of the pointwise alternative (outside the solver, cheap)
            threshold = configs[name].refresh_drift
            if np.abs(s.liquid_fraction[own] - r["pw_ref"][own]).max() > threshold:
                r["pointwise"] += 1
                r["pw_ref"] = s.liquid_fraction.copy()
    out = {}
    for name, s in solvers.items():
        r, tot = rec[name], rec[name]["totals"]
        out[name] = {"pressure_iterations": float(np.mean(r["iters"])),
                     "s_per_step": tot["step"] / steps,
                     "set_s_per_step": tot["set_liquid_fraction"] / steps,
                     "solve_s_per_step": tot["solve"] / steps,
                     "refactorizations": s.pressure.n_factorizations - r["n0"],
                     "max_residual": float(max(r["resid"]))}
        if configs[name].refactor_every is None:
            out[name]["pointwise_refactorizations"] = r["pointwise"]
    velocity = [0.0, speed * dz / dx, 0.0] if flow == "streak" else [speed, 0.0, rise]
    return out, {"dt_s": dt, "pattern_velocity_m_s": velocity}


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def stale_sweep(grid, shifts=(0.05, 0.1, 0.2, 0.5, 1.0, 2.0)) -> dict:
    """Iterations with a stale against a fresh preconditioner on the streak moved sideways."""
    from solver.fluid.krylov import AxialOperator
    from solver.fluid.operators import face_metric
    from solver.fluid.pressure import PressureConfig, PressureSolver
    from solver.parallel.halo import PeriodicExchange
    from solver.validation.mpi.fluid import RADIUS

    ex = PeriodicExchange(grid.ni, grid.halo)
    ps = PressureSolver(grid, ex, PressureConfig(refactor_every=0))
    dy = 2.0 * RADIUS / (grid.shape[1] - 1)
    cfm = np.zeros((3, 3) + grid.shape)

    def operator(phi, precond=None):
        face_metric(grid.s_x, grid.xi_x, phi, grid.wj, grid.wk, ps.i0, ps.i1, cfm)
        return AxialOperator(grid, ex, cfm, singular=True, precond=precond)

    b = np.random.default_rng(0).standard_normal(ps.nown)
    base = streak_liquid_fraction(grid, -0.25 * RADIUS)
    first = operator(base)
    # best of three: the machine may be shared
    t_set_fresh = min(_seconds(lambda: operator(base)) for _ in range(3))
    t_set_stale = min(_seconds(lambda: operator(base, first.precond)) for _ in range(3))
    ps.op = first
    _, info = ps.solve(b)
    rows = []
    for shift in shifts:
        phi = streak_liquid_fraction(grid, -0.25 * RADIUS + shift * dy)
        drift = float(np.abs(ps.section_mean(phi) - ps.section_mean(base)).max())
        ps.op = operator(phi, first.precond)
        _, stale = ps.solve(b)
        ps.op = operator(phi)
        _, fresh = ps.solve(b)
        rows.append({"shift_cells": shift, "drift": drift, "stale": stale.iterations,
                     "fresh": fresh.iterations})
    # per iteration from the stalest solve (the most iterations, so the fixed cost of a
    # solve, projection and residual check, weighs least)
    ps.op = operator(phi, first.precond)
    t_solve = min(_seconds(lambda: ps.solve(b)) for _ in range(3))
    return {"rows": rows, "fresh_iterations": info.iterations,
            "factorization_s": t_set_fresh - t_set_stale, "assembly_s": t_set_stale,
            "iteration_s": t_solve / stale.iterations}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--cells-per-step", type=float, default=0.2)
    ap.add_argument("--turbulence", default="k-epsilon")
    ap.add_argument("--flows", default=",".join(FLOWS))
    ap.add_argument("--policies", default="every_step,drift",
                    help="of " + ", ".join(_policies()))
    ap.add_argument("--quick", action="store_true", help="small grid (smoke test)")
    a = ap.parse_args()
    from solver.grid.pipe import FIRST_CELL, N_AXIAL, N_CROSS
    from solver.validation.problems import pipe_grid

    n_cross, n_axial = (12, 24) if a.quick else (N_CROSS, N_AXIAL)
    t0 = time.perf_counter()
    # the quick grid scales the wall cell with the section (the same mapping, coarser)
    grid = pipe_grid(n_cross, n_axial, first_cell=FIRST_CELL * N_CROSS / n_cross)
    res: dict = {"grid": {"n_axial": n_axial, "n_cross": n_cross,
                          "nodes": n_axial * (n_cross + 1) ** 2},
                 "turbulence": a.turbulence, "cells_per_step": a.cells_per_step,
                 "steps": a.steps, "warmup": a.warmup, "flows": {}}
    policies = _policies()
    for flow in a.flows.split(","):
        configs = {name: policies[name]() for name in a.policies.split(",")}
        out, setup = run_flow(grid, flow, configs, a.turbulence, a.steps, a.warmup,
                              a.cells_per_step)
        res["flows"][flow] = {**setup, **out}
        print(flow, out, file=sys.stderr, flush=True)     # progress
    res["stale"] = stale_sweep(grid)
    res["benchmark_wall_s"] = time.perf_counter() - t0
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
