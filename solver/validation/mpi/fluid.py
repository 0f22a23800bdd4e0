"""Decomposition checks: run the fluid on an axially split pipe over MPI ranks.

    mpiexec -n R python -m solver.validation.mpi.fluid OUT.npz [--steps 100] [--n-cross 8]
        [--n-axial 16] [--turbulence laminar|k-epsilon] [--counts 3,8,5]
        [--nonmatching 8,12/1,1]
        [--poiseuille [--nu --u-centre --t-end-diffusion] | --interface-check | --bench
         | --restart]

Each rank owns one axial block (``solver.parallel.halo.MPIAxialExchange``: near-equal
parts, the first ``n_axial mod R`` ranks one layer more, or the layers per rank given by
``--counts``), or, with ``--nonmatching CELLS/RANKS``, part of one of the grid blocks of
different sections (``multiblock.nonmatching_pipe``). The default flow is the low-Phi
blob case of the continuity validation (a moving 3D liquid-fraction field with a
Poiseuille start, so all three velocity components and the pressure are non-trivial);
rank 0 writes the gathered velocity, pressure (and k, eps) to OUT.npz. ``run(...,
comm=None)`` runs it serially in-process. ``--poiseuille`` (steady laminar flow on the
non-matching pipe), ``--interface-check`` (operator checks of the non-matching pipe) and
``--bench`` (the timed reference flow, OUT a JSON file) are the other modes.
"""

from __future__ import annotations

import argparse

import numpy as np

from solver import reference
from solver.fluid.geometry import from_periodic_grid
from solver.fluid.solver import FluidConfig, FluidSolver, uniform_drive

LENGTH = reference.PIPE_LENGTH
RADIUS = 0.5 * reference.PIPE_DIAMETER


def _setup(n_cross: int, n_axial: int, comm, nonmatching: tuple[tuple[int, ...],
                                                                 tuple[int, ...]] | None,
           counts: tuple[int, ...] | None = None):
    from solver.fluid.multiblock import nonmatching_pipe
    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange
    from solver.validation.problems import BETA

    halo = 3
    kw = {"diameter": 2 * RADIUS, "length": LENGTH, "first_cell": None, "beta": BETA}
    if nonmatching is not None:
        return nonmatching_pipe(comm, nonmatching[0], nonmatching[1], n_axial, halo=halo,
                                **kw)
    pg = make_pipe(n_axial=n_axial, n_cross=n_cross, **kw)
    if comm is None:
        ex = PeriodicExchange(n_axial, halo)
    else:
        ex = MPIAxialExchange(comm, n_axial, halo,
                              counts=None if counts is None else list(counts))
    return from_periodic_grid(pg, halo, ex.i_offset, ex.ni), ex


#: Axial speed of the low-Phi blob of the check flow (m/s).
BLOB_SPEED = 0.02


def blob_solver(grid, ex, turbulence: str, pressure=None,
                jacobi_below: float | None = None) -> FluidSolver:
    """The check flow at t = 0: a Poiseuille start under a constant drive, the blob set.

    Laminar: nu 1e-4 m^2/s, centreline 0.01 m/s, its Poiseuille drive; k-epsilon: water,
    0.5 m/s, drive 0.02 m/s^2, uniform k and a mixing-length epsilon. ``pressure``: an
    optional ``PressureConfig``; ``jacobi_below``: the config's diffusion_jacobi_below
    (None: the config's default, the FFT-mode preconditioner for every diffusion solve).
    """
    from solver.validation.problems import blob_liquid_fraction

    turb = turbulence == "k-epsilon"
    u_c = 0.5 if turb else 0.01
    force = 0.02 if turb else 4.0 * 1e-4 * u_c / RADIUS**2
    cfg = FluidConfig(nu=1.004e-6 if turb else 1e-4, turbulence=turbulence,
                      theta=1.0 if turb else 0.5,
                      **({} if pressure is None else {"pressure": pressure}),
                      **({} if jacobi_below is None
                         else {"diffusion_jacobi_below": jacobi_below}))
    s = FluidSolver(grid, ex, cfg, uniform_drive(lambda t: force))
    r = np.minimum(np.hypot(grid.x[1], grid.x[2]), RADIUS)
    u0 = np.zeros((3,) + grid.shape)
    u0[0] = u_c * (1.0 - (r / RADIUS) ** 2)
    s.set_velocity(u0)
    if turb:
        s.k[:] = 1e-4
        s.eps[:] = 0.09**0.75 * 1e-6 / (0.07 * RADIUS)
    s.set_liquid_fraction(blob_liquid_fraction(grid, 0.0, BLOB_SPEED, LENGTH))
    return s


def run(n_cross: int, n_axial: int, steps: int, turbulence: str = "laminar",
        comm=None, nonmatching=None, counts=None) -> dict[str, np.ndarray] | None:
    """Run the check problem; returns the gathered fields (on rank 0 / serially).

    ``nonmatching`` = (section cells per block, ranks per block) runs it on a pipe of
    axial blocks with different sections (``multiblock.nonmatching_pipe``); the fields
    are then returned per block (``u_b0``, ``p_b0``, ...). ``counts``: axial node layers
    per rank (ring order; default near-equal parts).

    Besides the fields (``u`` (3, n_axial, nj, nk) [m/s], ``p``, ``k``, ``eps`` (n_axial,
    nj, nk)) and per-step diagnostics, the single-block run returns the layout:
    ``layout`` (ranks, 2) = (first global layer, layers) of every rank, and ``x_owned``
    (n_axial,) the axial coordinate [m] of every rank's owned node layers in rank order
    (gathered without the exchanger's offsets), so a caller can check that the ranks
    cover every layer exactly once.
    """
    from solver.validation.problems import blob_liquid_fraction

    grid, ex = _setup(n_cross, n_axial, comm, nonmatching, counts)
    s = blob_solver(grid, ex, turbulence)
    speed = BLOB_SPEED
    dt = 0.25 * LENGTH / n_axial / speed
    iters, diff_iters, cont, volume = [], [], [], []
    for _ in range(steps):
        h = min(dt, s.stable_dt())  # CFL limit (a global max: same on every decomposition)
        info = s.step(h, liquid_fraction_new=blob_liquid_fraction(grid, s.t + h, speed, LENGTH))
        iters.append(info.pressure_iterations)
        diff_iters.append(info.diffusion_iterations)
        cont.append(info.continuity_residual)
        volume.append(ex.sum(float((s.liquid_fraction * s.vol)[s.i0:s.i1].sum())))
    own = slice(s.i0, s.i1)
    fields = {"u": np.ascontiguousarray(np.moveaxis(s.u[:, own], 0, -1)),
              "p": np.ascontiguousarray(s.p[own]), "k": np.ascontiguousarray(s.k[own]),
              "eps": np.ascontiguousarray(s.eps[own])}
    out = {"pressure_iterations": np.array(iters, float),
           "diffusion_iterations": np.array(diff_iters, float),
           "continuity_residual": np.array(cont, float),
           "liquid_volume": np.array(volume, float)}
    for key, val in fields.items():
        if nonmatching is None:
            out[key] = ex.gather(val)
        else:
            for b, part in enumerate(ex.gather_blocks(val) or []):
                out[f"{key}_b{b}"] = part
    for key in [k for k in out if k == "u" or k.startswith("u_b")]:
        out[key] = np.moveaxis(out[key], -1, 0)
    if nonmatching is None:
        mine = (ex.i_offset, ex.ni, grid.x[0, own, 0, 0].copy())
        parts = [mine] if comm is None else comm.gather(mine, root=0)
        if ex.rank == 0:
            out["layout"] = np.array([[p[0], p[1]] for p in parts], dtype=np.int64)
            out["x_owned"] = np.concatenate([p[2] for p in parts])
    return out if ex.rank == 0 else None


def poiseuille_nonmatching(comm, n_cross: tuple[int, ...], ranks_per_block: tuple[int, ...],
                           n_axial: int, nu: float = 1e-4, u_centre: float = 0.01,
                           t_end_diffusion: float = 2.5) -> dict[str, np.ndarray] | None:
    """Steady laminar pipe flow on a pipe of blocks with different sections.

    As the ``poiseuille`` validation case (backward Euler from rest for
    ``t_end_diffusion`` R^2/nu), on ``multiblock.nonmatching_pipe``. Returns on rank 0,
    per block: centreline velocity and flow rate (Simpson over the section) at the
    block's first owned layer; and the volume flux through every axial dual face of the
    domain, in axial order, and the worst continuity residual over the steps.
    """
    from solver.fluid.multiblock import nonmatching_pipe
    from solver.validation.problems import BETA, section_weights

    grid, ex = nonmatching_pipe(comm, n_cross, ranks_per_block, n_axial, diameter=2 * RADIUS,
                                length=LENGTH, first_cell=None, beta=BETA)
    force = 4.0 * nu * u_centre / RADIUS**2
    s = FluidSolver(grid, ex, FluidConfig(nu=nu, dt_max=0.05 * RADIUS**2 / nu, theta=1.0),
                    uniform_drive(lambda t: force))
    worst, iters = 0.0, []
    while s.t < t_end_diffusion * RADIUS**2 / nu:
        info = s.step()
        worst = max(worst, info.continuity_residual)
        iters.append(info.pressure_iterations)
    c = (grid.shape[1] - 1) // 2
    mine = np.array([[s.u[0, s.i0, c, c], float((section_weights(grid) * s.u[0, s.i0]).sum())]])
    # fluxes through the owned layers' upper faces, + the face below the first layer
    planes = s.flux[0, s.i0 - 1:s.i1].sum(axis=(1, 2))
    firsts = comm.gather((ex.block_id, mine) if ex.block.rank == 0 else None, root=0)
    faces = comm.gather((ex.i_offset, planes), root=0)
    if ex.rank != 0:
        return None
    blocks = np.concatenate([m for _, m in sorted((f for f in firsts if f is not None),
                                                  key=lambda t: t[0])])
    return {"centreline_u": blocks[:, 0], "flow_rate": blocks[:, 1],
            "plane_flux": np.concatenate([f for _, f in sorted(faces, key=lambda t: t[0])]),
            "continuity_residual": np.array(worst),
            "pressure_iterations": np.array(iters, float),
            "force": np.array(force), "nu": np.array(nu), "u_centre": np.array(u_centre)}


def interface_check(comm, n_cross: tuple[int, ...], n_axial: int) -> dict | None:
    """Operator checks of a non-matching pipe (``multiblock.nonmatching_pipe``, one rank
    per block), returned on rank 0:

    - ``fill_error``: max error of the interpolated ghost layers for the smooth field
      f = cos(2 pi x / L) exp(y / R) (1 + (z / R)^2), relative to max |f|, at both
      resolutions (``fill_error_interior``: without the wall ring);
    - ``null_constant``: max |A 1| (the pressure operator annihilates constants);
    - ``conservation``: |sum(A x)| / sum|A x| for random x (the interface fluxes are
      single-valued, so the discrete divergence telescopes to zero over the domain);
    - ``iterations``: BiCGSTAB iterations for a random compatible right-hand side with
      the blob Phi, at the given resolution and at twice it in every direction;
    - ``null_constant``, ``conservation`` at the given resolution.
    """
    from solver.fluid.multiblock import nonmatching_pipe
    from solver.fluid.pressure import PressureSolver
    from solver.validation.problems import BETA, blob_liquid_fraction

    out = {}
    for level, scale in enumerate((1, 2)):
        cells = tuple(scale * c for c in n_cross)
        grid, ex = nonmatching_pipe(comm, cells, (1,) * len(cells), scale * n_axial,
                                    diameter=2 * RADIUS, length=LENGTH, first_cell=None,
                                    beta=BETA)
        ps = PressureSolver(grid, ex)
        ps.set_liquid_fraction(blob_liquid_fraction(grid, 0.0, 0.0, LENGTH))
        rng = np.random.default_rng(ex.rank)
        b = rng.standard_normal(ps.nown)
        _, info = ps.solve(b)
        out.setdefault("iterations", []).append(info.iterations)
        x, y, z = grid.x
        exact = np.cos(2 * np.pi * x / LENGTH) * np.exp(y / RADIUS) * (1 + (z / RADIUS) ** 2)
        f = exact.copy()
        f[:ps.i0] = 0.0
        f[ps.i1:] = 0.0
        ex.fill(f)
        err = np.abs(f - exact) / np.abs(exact).max()
        out.setdefault("fill_error", []).append(ex.max(float(err.max())))
        out.setdefault("fill_error_interior", []).append(
            ex.max(float(err[:, 1:-1, 1:-1].max())))
        if level:
            continue
        out["null_constant"] = ex.max(float(np.abs(ps.matvec(np.ones(ps.nown))).max()))
        ax = ps.matvec(rng.standard_normal(ps.nown))
        out["conservation"] = abs(ex.sum(float(ax.sum()))) / ex.sum(float(np.abs(ax).sum()))
    if comm.Get_rank() != 0:
        return None
    return {k: np.array(v, float) for k, v in out.items()}


def bench(n_cross: int, n_axial: int, steps: int, warmup: int, turbulence: str,
          dt: float, comm=None, first_cell: float | None = None,
          jacobi_below: float = 0.0) -> dict | None:
    """Time ``steps`` steps of the reference oscillating pipe flow (after ``warmup``).

    Reference pipe grid of the grid package (``make_pipe`` defaults for the wall
    clustering, or a first cell of ``first_cell`` m), water, F(t) = U0 omega cos(omega t)
    with U0 = 0.15 m/s, T = 0.18 s (docs/model.md §5), Phi = 1; ``jacobi_below`` the
    config's ``diffusion_jacobi_below``. Returns timings on rank 0 / serially, with the
    mean BiCGSTAB iterations of the diffusion solves.
    """
    import time

    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange

    halo = 3
    pg = (make_pipe(n_axial=n_axial, n_cross=n_cross) if first_cell is None
          else make_pipe(n_axial=n_axial, n_cross=n_cross, first_cell=first_cell))
    ex = PeriodicExchange(n_axial, halo) if comm is None else MPIAxialExchange(comm, n_axial,
                                                                               halo)
    grid = from_periodic_grid(pg, halo, ex.i_offset, ex.ni)
    omega = 2 * np.pi / 0.18
    u0 = 0.15
    cfg = FluidConfig(turbulence=turbulence, theta=1.0 if turbulence != "laminar" else 0.5,
                      diffusion_jacobi_below=jacobi_below)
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


def fluid_restart(comm, turbulence: str, n1: int = 4, n2: int = 4,
                  drop: tuple[str, ...] = (),
                  jacobi_below: float | None = None) -> dict[str, float]:
    """Max |straight - restored| over u, p, k, eps and the face fluxes, over all ranks.

    The moving low-Phi blob on the reference pipe (8 x 8 x 16 cells): the liquid fraction
    changes every step, the pressure preconditioner is refactorized every 2nd change and
    the diffusion preconditioners every 10th step, so a restart at step ``n1`` must carry
    preconditioners factorized before it. ``straight``: n1 + n2 steps, taking the state
    at n1 (which must change nothing); ``restored``: that state in a fresh solver, n2
    steps. ``drop`` empties entries of the state before restoring (``uc_prev``,
    ``diffusion_preconditioners``: to show that the comparison sees them). ``comm`` None:
    one block, no MPI. ``jacobi_below``: as :func:`blob_solver` (a diagonal preconditioner
    carries no state; the default FFT-mode ones are reused across the restart).
    """
    from solver.fluid.pressure import PressureConfig
    from solver.validation.problems import blob_liquid_fraction

    n_axial = 16
    grid, ex = _setup(8, n_axial, comm, None, None)
    pressure = PressureConfig(refactor_every=2)
    speed, length = BLOB_SPEED, LENGTH
    dt = 0.25 * length / n_axial / speed

    def steps(s: FluidSolver, n: int) -> None:
        for _ in range(n):   # a fixed step: preconditioners are reused only while dt is
            s.step(h, liquid_fraction_new=blob_liquid_fraction(grid, s.t + h, speed, length))

    straight = blob_solver(grid, ex, turbulence, pressure, jacobi_below)
    h = min(dt, 0.5 * straight.stable_dt())
    steps(straight, n1)
    state = straight.state()
    steps(straight, n2)
    restored = blob_solver(grid, ex, turbulence, pressure, jacobi_below)
    emptied = {"uc_prev": None, "diffusion_preconditioners": {}}
    restored.restore({k: emptied[k] if k in drop else v for k, v in state.items()})
    steps(restored, n2)
    own = slice(grid.halo, grid.halo + grid.ni)
    worst = {name: ex.max(float(np.abs(getattr(straight, name)[..., own, :, :]
                                       - getattr(restored, name)[..., own, :, :]).max()))
             for name in ("u", "p", "k", "eps", "flux")}
    worst["time"] = abs(straight.t - restored.t)
    return worst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m solver.validation.mpi.fluid")
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--n-cross", type=int, default=8)
    ap.add_argument("--n-axial", type=int, default=16)
    ap.add_argument("--turbulence", default="laminar")
    ap.add_argument("--counts", metavar="N0,N1,...",
                    help="axial node layers per rank (default: near-equal parts)")
    ap.add_argument("--nonmatching", metavar="CELLS/RANKS",
                    help="blocks with different sections, e.g. 8,12/1,1 (cells per "
                         "section side / ranks per block)")
    ap.add_argument("--poiseuille", action="store_true",
                    help="steady Poiseuille flow on the --nonmatching pipe instead")
    ap.add_argument("--nu", type=float, default=1e-4, help="--poiseuille viscosity [m^2/s]")
    ap.add_argument("--u-centre", type=float, default=0.01,
                    help="--poiseuille centreline velocity [m/s]")
    ap.add_argument("--t-end-diffusion", type=float, default=2.5,
                    help="--poiseuille run length [R^2/nu]")
    ap.add_argument("--interface-check", action="store_true",
                    help="operator checks of the --nonmatching pipe instead")
    ap.add_argument("--restart", action="store_true",
                    help="state/restore in a fresh solver against the straight run instead")
    ap.add_argument("--bench", action="store_true",
                    help="time the steps instead; OUT is then a JSON file")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--first-cell", type=float, default=None,
                    help="--bench: the wall's first cell [m] (default make_pipe's)")
    ap.add_argument("--jacobi-below", type=float, default=0.0,
                    help="--bench: FluidConfig.diffusion_jacobi_below (0: off)")
    a = ap.parse_args(argv)
    from solver.parallel.halo import world_comm

    if a.bench:
        import json

        res = bench(a.n_cross, a.n_axial, a.steps, a.warmup, a.turbulence, a.dt, world_comm(),
                    a.first_cell, a.jacobi_below)
        if res is not None:
            with open(a.out, "w") as fh:
                json.dump(res, fh)
        return 0
    nonmatching = None
    if a.nonmatching:
        cells, ranks = a.nonmatching.split("/")
        nonmatching = (tuple(int(v) for v in cells.split(",")),
                       tuple(int(v) for v in ranks.split(",")))
    if a.restart:
        res = fluid_restart(world_comm(), a.turbulence)
    elif a.interface_check:
        res = interface_check(world_comm(), nonmatching[0], a.n_axial)
    elif a.poiseuille:
        res = poiseuille_nonmatching(world_comm(), *nonmatching, a.n_axial, a.nu, a.u_centre,
                                     a.t_end_diffusion)
    else:
        counts = None if not a.counts else tuple(int(v) for v in a.counts.split(","))
        res = run(a.n_cross, a.n_axial, a.steps, a.turbulence, world_comm(), nonmatching,
                  counts)
    if res is not None:
        np.savez(a.out, **res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
