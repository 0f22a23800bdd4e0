"""MPI entry points of the checks that need several ranks (``mpiexec -n N python -m ...``).

    mpiexec -n R python -m solver.validation.mpi.halo halo-adjoint OUT.npz
        [--layout axial|blocks] [--n-axial 17]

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


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m solver.validation.mpi.halo")
    sub = ap.add_subparsers(dest="check", required=True)
    halo = sub.add_parser("halo-adjoint", help="accumulate is the transpose of fill")
    halo.add_argument("out")
    halo.add_argument("--layout", choices=("axial", "blocks"), default="axial")
    halo.add_argument("--n-axial", type=int, default=17)
    a = ap.parse_args()

    from solver.parallel.halo import world_comm

    comm = world_comm()
    res = halo_adjoint(comm, a.layout, a.n_axial)
    if comm.Get_rank() == 0:
        np.savez(a.out, **res)


if __name__ == "__main__":
    main()
