"""MPI entry points of the checks that need several ranks (``mpiexec -n N python -m ...``).

    mpiexec -n R python -m solver.validation.mpi_checks halo-adjoint OUT.npz
        [--layout axial|blocks] [--n-axial 17]

    mpiexec -n R python -m solver.validation.mpi_checks fluid-restart OUT.npz
        [--turbulence laminar|k-epsilon]

``fluid-restart``: :func:`fluid_restart`, a liquid run continued from ``FluidSolver.state``
in a fresh solver equals the uninterrupted run bit for bit on every rank.

``halo-adjoint``: the exchanger's ``accumulate`` is the transpose of its ``fill``. For a
random owned field x and random ghost values g, ``<fill(x), g>`` over ghost layers equals
``<x, accumulate(g)>`` over owned layers (summed over ranks), the global sum of g is
unchanged by accumulating it, and the ghosts are zero afterwards. ``--layout axial``: one
matching block split over the ranks (``MPIAxialExchange``, uneven splits included);
``blocks``: grid blocks of different sections, one rank each (``MPIBlockExchange``).
Rank 0 writes the measured relative errors to OUT.npz.
"""

from __future__ import annotations

import argparse

import numpy as np


def halo_adjoint(comm, layout: str, n_axial: int) -> dict[str, float]:
    """Measure the fill/accumulate transpose identity on ``comm``; see the module doc."""
    from solver.parallel.halo import MPIAxialExchange

    halo = 3
    if layout == "axial":
        ex = MPIAxialExchange(comm, n_axial, halo)
        section = (5, 4)
    else:
        from solver.fluid.multiblock import nonmatching_pipe

        n_cross = (8, 12, 16)[:comm.Get_size()]
        _, ex = nonmatching_pipe(comm, n_cross, (1,) * len(n_cross), n_axial, halo=halo,
                                 first_cell=None, beta=1.2)
        section = ex.section
    return adjoint_errors(ex, section, np.random.default_rng(17 + ex.rank))


def adjoint_errors(ex, section: tuple[int, int], rng: np.random.Generator) -> dict[str, float]:
    """The transpose identity and sum conservation of ``ex.accumulate`` (relative errors).

    Vector fields (3, ni + 2 halo, nj, nk) of random values on ``section`` = (nj, nk).
    """
    h, n = ex.halo, ex.ni
    shape = (3, n + 2 * h) + tuple(section)
    owned = np.zeros(shape, dtype=bool)
    owned[:, h:h + n] = True
    x = np.where(owned, rng.random(shape), 0.0)
    ex.fill(x)
    g = np.where(owned, 0.0, rng.random(shape))
    acc = g.copy()
    ex.accumulate(acc)
    ghost_product = np.where(owned, 0.0, x * g)
    lhs = ex.sum(float(ghost_product.sum()))
    rhs = ex.sum(float(np.sum(x * acc, where=owned)))
    scale = ex.sum(float(np.abs(ghost_product).sum()))
    total = ex.sum(float(g.sum()))
    return {
        "adjoint": abs(lhs - rhs) / scale,
        "sum": abs(ex.sum(float(acc.sum())) - total) / total,
        "ghosts_left": ex.max(float(np.abs(np.where(owned, 0.0, acc)).max())),
        "ghost_product": scale,
    }


def fluid_restart(comm, turbulence: str, n1: int = 4, n2: int = 4,
                  drop: tuple[str, ...] = ()) -> dict[str, float]:
    """Max |straight - restored| over u, p, k, eps and the face fluxes, over all ranks.

    The moving low-Phi blob on the reference pipe (8 x 8 x 16 cells): the liquid fraction
    changes every step, the pressure preconditioner is refactorized every 2nd change and
    the diffusion preconditioners every 10th step, so a restart at step ``n1`` must carry
    preconditioners factorized before it. ``straight``: n1 + n2 steps, taking the state
    at n1 (which must change nothing); ``restored``: that state in a fresh solver, n2
    steps. ``drop`` removes entries from the state before restoring (to show that the
    comparison sees them). ``comm`` None: one block, no MPI.
    """
    from solver.fluid.geometry import from_periodic_grid
    from solver.fluid.pressure import PressureConfig
    from solver.fluid.solver import FluidConfig, FluidSolver, uniform_drive
    from solver.fluid.validation import blob_liquid_fraction
    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange

    length, radius, n_axial, halo = 0.09, 0.025, 16, 3
    pg = make_pipe(diameter=2 * radius, length=length, n_axial=n_axial, n_cross=8,
                   first_cell=None, beta=1.2)
    ex = (PeriodicExchange(n_axial, halo) if comm is None
          else MPIAxialExchange(comm, n_axial, halo))
    grid = from_periodic_grid(pg, halo, ex.i_offset, ex.ni)
    turb = turbulence == "k-epsilon"
    cfg = FluidConfig(nu=1.004e-6 if turb else 1e-4, turbulence=turbulence,
                      theta=1.0 if turb else 0.5, pressure=PressureConfig(refactor_every=2))
    speed, dt = 0.02, 0.25 * length / n_axial / 0.02

    def fresh() -> FluidSolver:
        s = FluidSolver(grid, ex, cfg, uniform_drive(lambda t: 0.02 if turb else 0.0016))
        r = np.minimum(np.hypot(grid.x[1], grid.x[2]), radius)
        u0 = np.zeros((3,) + grid.shape)
        u0[0] = (0.5 if turb else 0.01) * (1.0 - (r / radius) ** 2)
        s.set_velocity(u0)
        if turb:
            s.k[:] = 1e-4
            s.eps[:] = 0.09**0.75 * 1e-6 / (0.07 * radius)
        s.set_liquid_fraction(blob_liquid_fraction(grid, 0.0, speed, length))
        return s

    def steps(s: FluidSolver, n: int) -> None:
        for _ in range(n):   # a fixed step: preconditioners are reused only while dt is
            s.step(h, liquid_fraction_new=blob_liquid_fraction(grid, s.t + h, speed, length))

    straight = fresh()
    h = min(dt, 0.5 * straight.stable_dt())
    steps(straight, n1)
    state = straight.state()
    steps(straight, n2)
    restored = fresh()
    restored.restore({k: v for k, v in state.items() if k not in drop}
                     | {k: None for k in drop if k in ("uc_prev",)}
                     | {k: {} for k in drop if k == "diffusion_preconditioners"})
    steps(restored, n2)
    own = slice(grid.halo, grid.halo + grid.ni)
    worst = {name: ex.max(float(np.abs(getattr(straight, name)[..., own, :, :]
                                       - getattr(restored, name)[..., own, :, :]).max()))
             for name in ("u", "p", "k", "eps", "flux")}
    worst["time"] = abs(straight.t - restored.t)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m solver.validation.mpi_checks")
    sub = ap.add_subparsers(dest="check", required=True)
    halo = sub.add_parser("halo-adjoint", help="accumulate is the transpose of fill")
    halo.add_argument("out")
    halo.add_argument("--layout", choices=("axial", "blocks"), default="axial")
    halo.add_argument("--n-axial", type=int, default=17)
    restart = sub.add_parser("fluid-restart", help="liquid state/restore is bitwise")
    restart.add_argument("out")
    restart.add_argument("--turbulence", choices=("laminar", "k-epsilon"), default="laminar")
    a = ap.parse_args()

    from solver.parallel.halo import world_comm

    comm = world_comm()
    if a.check == "halo-adjoint":
        res = halo_adjoint(comm, a.layout, a.n_axial)
    else:
        res = fluid_restart(comm, a.turbulence)
    if comm.Get_rank() == 0:
        np.savez(a.out, **res)


if __name__ == "__main__":
    main()
