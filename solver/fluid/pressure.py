"""The pressure equation div(Phi grad phi) = s: operator, preconditioner, Krylov solver.

Discrete equation (integrated over dual cells, ``operators``): A phi = b with A = D G,
Neumann walls (no face beyond a wall) and periodic ends. A is singular with constant left
and right null vectors (fluxes telescope; G annihilates constants), so b is projected onto
sum(b) = 0 and phi is returned with zero mean.

Solver: right-preconditioned BiCGSTAB (A is not symmetric on a non-orthogonal grid: the
cross-derivative faces average nodal central differences), relative residual
||b - A phi|| / ||b|| <= tol (1e-8 by default), dot products reduced over all blocks.

Preconditioner (MODEL.md section 7): the face coefficients are averaged along the axis,
which makes the operator shift-invariant in i, so an FFT along the periodic axis splits it
into one 2D problem per axial mode k:

    M_k = C_0 + C_{+1} e^{i kappa_k} + C_{-1} e^{-i kappa_k},   kappa_k = 2 pi k / N,

each factorized once by sparse LU (mode 0, singular, is bordered with the constraint
sum(phi) = 0). For a straight pipe with uniform Phi this is the exact inverse; for Phi
varying in space (0.4..1) it is spectrally equivalent with bounds independent of the mesh
size, so the iteration count stays flat under refinement. Blocks gather the residual along
the axis for the FFT (the cross-section is small); each rank then applies the whole
preconditioner, so the iteration history does not depend on the decomposition.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .geometry import FluidGrid
from .krylov import AxialOperator, ReferencePreconditioner
from .operators import axial_face_share, face_metric, match_interface_flux

if TYPE_CHECKING:
    from solver.parallel.halo import HaloExchange


@dataclass(frozen=True)
class PressureConfig:
    """Numerics of the pressure solve.

    tol : relative residual target ||b - A phi|| / ||b||.
    maxiter : BiCGSTAB iteration cap (a failure to converge raises).
    refactor_every : rebuild the FFT/LU preconditioner from the current Phi every this many
        ``set_liquid_fraction`` calls (1 = always, 0 = only the first time).
    """

    tol: float = 1e-8
    maxiter: int = 200
    refactor_every: int = 1


@dataclass
class SolveInfo:
    """Outcome of one pressure solve."""

    iterations: int
    residual: float
    rhs_norm: float


class PressureSolver:
    """A phi = b on one block of an axially decomposed periodic domain.

    Parameters
    ----------
    grid : the block's metric arrays (axial halo >= 1).
    exchange : halo/reduction interface (``solver.parallel.halo``).
    config : tolerances and refactorization policy.
    """

    def __init__(self, grid: FluidGrid, exchange: HaloExchange,
                 config: PressureConfig | None = None):
        self.grid = grid
        self.ex = exchange
        self.cfg = config or PressureConfig()
        self.i0, self.i1 = grid.halo, grid.halo + grid.ni
        self.shape = grid.shape
        self.nown = grid.ni * grid.shape[1] * grid.shape[2]
        self.op: AxialOperator | None = None
        # unknowns of the whole domain (blocks may have different sections)
        self._n_total = exchange.sum(float(self.nown))
        self.interface_share = axial_face_share(grid, self.i1 - 1)
        self._nset = 0
        self.set_liquid_fraction(np.ones(self.shape))

    def set_liquid_fraction(self, liquid_fraction: np.ndarray) -> None:
        """(Re)build G and A for the liquid fraction (NI, nj, nk), halo filled."""
        g = self.grid
        cfm = np.zeros((3, 3) + self.shape)
        face_metric(g.s_x, g.xi_x, np.ascontiguousarray(liquid_fraction), g.wj, g.wk, self.i0,
                    self.i1, cfm)
        every = self.cfg.refactor_every
        old = self.op
        keep = old is not None and not (every > 0 and self._nset % every == 0)
        reference = None
        if self.ex.interfaces:
            if getattr(self.ex, "reference", None) is None:
                raise ValueError("a pressure solve across non-matching interfaces needs the "
                                 "exchange's reference lattice (multiblock.nonmatching_pipe)")
            reference = (old.reference if keep
                         else ReferencePreconditioner(self.ex, liquid_fraction, True))
        self.op = AxialOperator(g, self.ex, cfm, singular=True,
                                precond=old.precond if keep else None, reference=reference)
        if not keep:
            self.factored_liquid_fraction = np.array(liquid_fraction, dtype=float)
        self._nset += 1

    def factorization_state(self) -> dict[str, np.ndarray | int]:
        """What rebuilds the current preconditioner bit for bit (see :meth:`restore`)."""
        return {"factored_liquid_fraction": self.factored_liquid_fraction.copy(),
                "n_set": self._nset}

    def restore(self, liquid_fraction: np.ndarray, factored_liquid_fraction: np.ndarray,
                n_set: int) -> None:
        """Operator for ``liquid_fraction``, preconditioner factorized at the other Phi.

        The preconditioner may be older than the operator (``refactor_every`` > 1), so a
        restart refactorizes it from the liquid fraction it was built from, then builds
        the operator for the current one around it; ``n_set`` keeps the refactorization
        schedule where it was.
        """
        self.op = None
        self.set_liquid_fraction(factored_liquid_fraction)
        if not np.array_equal(liquid_fraction, factored_liquid_fraction):
            self._nset = 1     # off every refactorization multiple: keep what was built
            self.set_liquid_fraction(liquid_fraction)
            self.factored_liquid_fraction = np.array(factored_liquid_fraction, dtype=float)
        self._nset = int(n_set)

    @property
    def A(self):
        """The sparse operator (n_owned, N) acting on halo-filled arrays."""
        return self.op.K

    @property
    def G(self):
        """The sparse face-gradient matrix (3 N, N)."""
        return self.op.G

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """A x for owned values ``x`` (flat, n_owned)."""
        return self.op.matvec(x)

    def face_gradient(self, phi_full: np.ndarray) -> np.ndarray:
        """G phi as face fluxes (3, NI, nj, nk); ``phi_full`` has its halo filled."""
        flux = (self.op.G @ phi_full.ravel()).reshape((3,) + self.shape)
        match_interface_flux(self.ex, flux, self.i0, self.i1, self.interface_share)
        return flux

    def project_rhs(self, b: np.ndarray) -> np.ndarray:
        """b minus its global mean: the part of b in the range of A."""
        return b - self.ex.sum(float(b.sum())) / self._n_total

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        """Solve A phi = P b (P: projection onto the range) by preconditioned BiCGSTAB.

        Parameters
        ----------
        b : (n_owned,) right-hand side, integrated over dual cells.
        x0 : optional initial guess (n_owned,).

        Returns
        -------
        phi (n_owned,) with zero global mean, and the iteration count and final
        relative residual (recomputed from the returned phi).
        """
        b = self.project_rhs(np.asarray(b, float).ravel())
        bn = np.sqrt(self.op.dot(b, b))
        if bn == 0.0:
            return np.zeros_like(b), SolveInfo(0, 0.0, 0.0)
        x, it, _ = self.op.solve(b, self.cfg.tol, self.cfg.maxiter, x0)
        x = x - self.ex.sum(float(x.sum())) / self._n_total
        r = b - self.matvec(x)
        return x, SolveInfo(it, np.sqrt(self.op.dot(r, r)) / bn, bn)
