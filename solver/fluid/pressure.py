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

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .geometry import FluidGrid
from .operators import assemble_divergence, assemble_face_gradient, face_metric


@dataclass(frozen=True)
class PressureConfig:
    """Numerics of the pressure solve.

    tol : relative residual target ||b - A phi|| / ||b||.
    maxiter : BiCGSTAB iteration cap (a failure to converge raises).
    refactor_every : rebuild the FFT/LU preconditioner from the current Phi every this many
        ``set_phi`` calls (1 = always, 0 = only the first time).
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


class FFTModePreconditioner:
    """Exact inverse of the axially averaged operator, by FFT + one sparse LU per mode."""

    def __init__(self, c_minus: sp.csr_matrix, c_zero: sp.csr_matrix, c_plus: sp.csr_matrix,
                 n_axial: int):
        self.n = n_axial
        self.m = c_zero.shape[0]
        self.lu = []
        for k in range(n_axial // 2 + 1):
            kap = 2.0 * np.pi * k / n_axial
            if k == 0:
                a0 = (c_minus + c_zero + c_plus).tocsr()
                one = sp.csr_matrix(np.ones((self.m, 1)))
                bordered = sp.bmat([[a0, one], [one.T, None]], format="csc")
                self.lu.append(spla.splu(bordered))
            elif 2 * k == n_axial:
                self.lu.append(spla.splu((c_zero - c_plus - c_minus).tocsc()))
            else:
                mk = (c_zero.astype(complex) + np.exp(1j * kap) * c_plus
                      + np.exp(-1j * kap) * c_minus)
                self.lu.append(spla.splu(mk.tocsc()))

    def apply(self, r: np.ndarray) -> np.ndarray:
        """M^{-1} r for the global residual ``r`` (n_axial, m); result has zero mean."""
        rh = np.fft.rfft(r, axis=0)
        yh = np.empty_like(rh)
        for k, lu in enumerate(self.lu):
            if k == 0:
                sol = lu.solve(np.concatenate([rh[0].real, [0.0]]))
                yh[0] = sol[:-1]
            elif 2 * k == self.n:
                yh[k] = lu.solve(np.ascontiguousarray(rh[k].real))
            else:
                yh[k] = lu.solve(rh[k])
        return np.fft.irfft(yh, n=self.n, axis=0)


class PressureSolver:
    """A phi = b on one block of an axially decomposed periodic domain.

    Parameters
    ----------
    grid : the block's metric arrays (axial halo >= 1).
    exchange : halo/reduction interface (``solver.parallel.halo``).
    config : tolerances and refactorization policy.
    """

    def __init__(self, grid: FluidGrid, exchange, config: PressureConfig | None = None):
        self.grid = grid
        self.ex = exchange
        self.cfg = config or PressureConfig()
        self.i0, self.i1 = grid.halo, grid.halo + grid.ni
        self.shape = grid.shape
        self.nown = grid.ni * grid.shape[1] * grid.shape[2]
        self.div = assemble_divergence(self.shape, self.i0, self.i1)
        self.precond: FFTModePreconditioner | None = None
        self._nset = 0
        self._work = np.zeros(self.shape)
        self.set_phi(np.ones(self.shape))

    # -- operator -------------------------------------------------------------------------
    def set_phi(self, phi: np.ndarray) -> None:
        """(Re)build G and A for the liquid fraction ``phi`` (NI, nj, nk), halo filled."""
        g = self.grid
        cfm = np.zeros((3, 3) + self.shape)
        face_metric(g.s_x, g.xi_x, np.ascontiguousarray(phi), g.wj, g.wk, self.i0, self.i1,
                    cfm)
        self.cfm = cfm
        self.G = assemble_face_gradient(cfm, self.i0, self.i1)
        self.A = (self.div @ self.G).tocsr()
        every = self.cfg.refactor_every
        if self.precond is None or (every > 0 and self._nset % every == 0):
            self.precond = self._build_precond(cfm)
        self._nset += 1

    def _build_precond(self, cfm: np.ndarray) -> FFTModePreconditioner:
        nj, nk = self.shape[1:]
        avg = self.ex.sum(cfm[:, :, self.i0:self.i1].sum(axis=2)) / self.ex.ni_global
        mini = np.repeat(avg[:, :, None], 5, axis=2)  # 3 owned slices + 1 halo each side
        gm = assemble_face_gradient(np.ascontiguousarray(mini), 1, 4)
        am = (assemble_divergence((5, nj, nk), 1, 4) @ gm).tocsr()
        m = nj * nk
        mid = am[m:2 * m]  # rows of the middle owned slice (array slice 2)
        blocks = [mid[:, s * m:(s + 1) * m] for s in (1, 2, 3)]
        return FFTModePreconditioner(blocks[0], blocks[1], blocks[2], self.ex.ni_global)

    # -- vectors --------------------------------------------------------------------------
    def _full(self, x: np.ndarray) -> np.ndarray:
        w = self._work
        w[self.i0:self.i1] = x.reshape((self.grid.ni,) + self.shape[1:])
        self.ex.fill(w)
        return w

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """A x for owned values ``x`` (flat, n_owned)."""
        return self.A @ self._full(x).ravel()

    def face_gradient(self, phi_full: np.ndarray) -> np.ndarray:
        """G phi as face fluxes (3, NI, nj, nk); ``phi_full`` has its halo filled."""
        return (self.G @ phi_full.ravel()).reshape((3,) + self.shape)

    def _dot(self, a: np.ndarray, b: np.ndarray) -> float:
        return float(self.ex.sum(float(a @ b)))

    def _prec(self, r: np.ndarray) -> np.ndarray:
        nj, nk = self.shape[1:]
        glob = self.ex.gather(r.reshape(self.grid.ni, nj * nk))
        y = self.precond.apply(glob)
        off = self.ex.i_offset
        return np.ascontiguousarray(y[off:off + self.grid.ni]).ravel()

    def project_rhs(self, b: np.ndarray) -> np.ndarray:
        """b minus its global mean: the part of b in the range of A."""
        n = self.ex.ni_global * self.shape[1] * self.shape[2]
        return b - self.ex.sum(float(b.sum())) / n

    # -- solve ----------------------------------------------------------------------------
    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, SolveInfo]:
        """Solve A phi = P b (P: projection onto the range) by preconditioned BiCGSTAB.

        Parameters
        ----------
        b : (n_owned,) right-hand side, integrated over dual cells.
        x0 : optional initial guess (n_owned,).

        Returns
        -------
        phi (n_owned,) with zero global mean, and the iteration count and final
        relative residual.
        """
        b = self.project_rhs(np.asarray(b, float).ravel())
        bn = np.sqrt(self._dot(b, b))
        x = np.zeros_like(b) if x0 is None else np.array(x0, float).ravel()
        if bn == 0.0:
            return np.zeros_like(b), SolveInfo(0, 0.0, 0.0)
        tol = self.cfg.tol
        r = b - self.matvec(x)
        rn = np.sqrt(self._dot(r, r))
        if rn <= tol * bn:
            return x, SolveInfo(0, rn / bn, bn)
        rhat = r.copy()
        rho = alpha = omega = 1.0
        v = np.zeros_like(b)
        p = np.zeros_like(b)
        for it in range(1, self.cfg.maxiter + 1):
            rho_new = self._dot(rhat, r)
            beta = (rho_new / rho) * (alpha / omega)
            p = r + beta * (p - omega * v)
            ph = self._prec(p)
            v = self.matvec(ph)
            alpha = rho_new / self._dot(rhat, v)
            s = r - alpha * v
            sn = np.sqrt(self._dot(s, s))
            if sn <= tol * bn:
                x += alpha * ph
                return self._finish(x, b, bn, it)
            sh = self._prec(s)
            t = self.matvec(sh)
            tt, ts = self.ex.sum(np.array([t @ t, t @ s]))
            omega = ts / tt
            x += alpha * ph + omega * sh
            r = s - omega * t
            rho = rho_new
            rn = np.sqrt(self._dot(r, r))
            if rn <= tol * bn:
                return self._finish(x, b, bn, it)
        raise RuntimeError(f"pressure BiCGSTAB did not reach {tol:g} in {self.cfg.maxiter} "
                           f"iterations (relative residual {rn / bn:.3e})")

    def _finish(self, x: np.ndarray, b: np.ndarray, bn: float, it: int):
        n = self.ex.ni_global * self.shape[1] * self.shape[2]
        x = x - self.ex.sum(float(x.sum())) / n
        r = b - self.matvec(x)
        res = np.sqrt(self._dot(r, r)) / bn
        return x, SolveInfo(it, res, bn)
