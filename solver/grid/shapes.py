"""A non-prismatic duct: the reference pipe with a smooth periodic constriction.

Wall radius R(x) = R₀ [1 − δ (1 − cos(2π (x − x0)/L)) / 2]: R₀ at the periodic seam,
R₀ (1 − δ) at mid-length, C^∞ and periodic, so the duct closes on itself like the pipe.
Wall nodes sit at the pipe's section positions scaled by R(x_i); the start is the
plane-wise section TFI; the TTM solve is fully 3D and periodic (interior nodes move
axially too), with the pipe's dimensionless control functions.
"""

from __future__ import annotations

import numpy as np

from solver.grid.domain import PeriodicGrid
from solver.grid.elliptic import solve_elliptic
from solver.grid.pipe import (
    DIAMETER,
    LENGTH,
    N_AXIAL,
    N_CROSS,
    pipe_control,
    section_distribution,
    section_tfi,
)


def constriction_radius(x: np.ndarray, radius: float, length: float, depth: float,
                        x0: float = 0.0) -> np.ndarray:
    """Wall radius R(x), m (see module docstring)."""
    return radius * (1.0 - depth * 0.5 * (1.0 - np.cos(2 * np.pi * (x - x0) / length)))


def make_constriction(depth: float = 0.2, diameter: float = DIAMETER,
                      length: float = LENGTH, n_axial: int = N_AXIAL,
                      n_cross: int = N_CROSS, first_cell: float | None = None,
                      beta: float | None = None, x0: float = 0.0, tol: float = 1e-10,
                      max_iter: int = 40000) -> PeriodicGrid:
    """Periodic pipe with a smooth constriction of relative depth ``depth``.

    Parameters as :func:`solver.grid.pipe.make_pipe`; ``first_cell`` defaults to the
    uniform section spacing unless given.

    Returns
    -------
    PeriodicGrid; ``info["residual"]`` is the 3D residual history.
    """
    radius = 0.5 * diameter
    s = section_distribution(n_cross, diameter, first_cell, beta)
    sec = section_tfi(s, 1.0)
    xs = x0 + length * np.arange(n_axial) / n_axial
    rad = constriction_radius(xs, radius, length, depth, x0)
    start = sec[None] * rad[:, None, None, None]
    start[..., 0] = xs[:, None, None]
    res = solve_elliptic(start, pipe_control(s, n_axial), periodic=True,
                         period=np.array([length, 0.0, 0.0]), tol=tol, max_iter=max_iter)
    if not res.converged:
        raise RuntimeError(f"constriction solve did not converge: drop {res.drop:.2e}")
    nodes = np.concatenate([res.nodes, res.nodes[:1] + np.array([length, 0.0, 0.0])])
    return PeriodicGrid(np.ascontiguousarray(nodes), float(length), float(x0),
                        {"residual": res.residual, "depth": depth, "s": s})
