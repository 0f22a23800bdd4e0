"""Distributed Krylov solver and the FFT-mode preconditioner of axially periodic operators.

An :class:`AxialOperator` is a sparse operator of the vertex-centred scheme,

    K = D G(C) + diag(d),

with face coefficients C (3, 3, NI, nj, nk) (``operators.assemble_face_gradient``), an
optional diagonal d and optional Dirichlet rows (replaced by identity rows). It acts on
the owned values of one axial block; the halo columns are filled by the block exchanger
before each product.

Preconditioner (docs/model.md §2, step 3 of the discretisation): C and d averaged along
the axis (global average) make K shift-invariant in i, so an FFT along the periodic axis
splits it into one 2D problem per axial mode k,
M_k = C_0 + C_{+1} e^{i kappa_k} + C_{-1} e^{-i kappa_k}, each factorized once by sparse
LU. A singular operator (pure Neumann pressure) borders mode 0 with the constraint
sum(x) = 0. For operators whose coefficients do not depend on i (straight pipe, uniform
Phi) this is the exact inverse; for coefficients varying in space by a bounded factor it
is spectrally equivalent with mesh-independent bounds. The residual is gathered along the
axis for the FFT (small cross-sections); the axial modes are shared out over the ranks and
gathered back, so every rank holds the same result and the iterations do not depend on the
decomposition.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .geometry import FluidGrid
from .operators import (
    assemble_divergence,
    assemble_face_gradient,
    axial_face_share,
    face_metric,
)

if TYPE_CHECKING:
    from solver.parallel.halo import HaloExchange


def global_dots(exchange: HaloExchange
                ) -> Callable[[list[tuple[np.ndarray, np.ndarray]]], np.ndarray]:
    """Batched global dot products: pairs of (nsys, n) arrays -> (npairs, nsys), one sum.

    Summed by numpy's pairwise reduction rather than BLAS ddot: a threaded BLAS on a
    shared, oversubscribed machine spin-waits (measured 20 ms per 30k-element dot), and
    one reduction per batch keeps the number of collectives (latency-bound on a loaded
    machine) at three per BiCGSTAB iteration.
    """
    def dots(pairs):
        loc = np.array([np.multiply(a, b).sum(axis=-1) for a, b in pairs])
        return np.asarray(exchange.sum(loc))

    return dots


def bicgstab(matvec: Callable[[np.ndarray], np.ndarray],
             prec: Callable[[np.ndarray], np.ndarray], b: np.ndarray,
             dots: Callable[[list[tuple[np.ndarray, np.ndarray]]], np.ndarray], tol: float,
             maxiter: int, x0: np.ndarray | None = None, scale: np.ndarray | None = None
             ) -> tuple[np.ndarray, int, float]:
    """Right-preconditioned BiCGSTAB (van der Vorst 1992) for one or several systems.

    ``b`` is (n,) or (nsys, n) (independent systems with the same operator, solved in
    lockstep so that they share the collectives); ``matvec`` and ``prec`` act on
    (nsys, n) arrays; ``dots`` is :func:`global_dots`. A system stops updating once
    ||b - K x|| <= tol ||s||, s = ``scale`` (the part of ``b`` the residual is to be
    measured against, shaped like ``b``; by default ``b`` itself); returns (x, iterations,
    largest relative residual) and raises if ``maxiter`` iterations do not reach ``tol``.
    """
    one = b.ndim == 1
    b2 = np.atleast_2d(np.asarray(b, float))
    s2 = b2 if scale is None else np.atleast_2d(np.asarray(scale, float))
    x = np.zeros_like(b2) if x0 is None else np.array(np.atleast_2d(x0), float)
    r = b2 - matvec(x) if x0 is not None else b2.copy()
    rr, bb = dots([(r, r), (s2, s2)])
    bn = np.sqrt(bb)
    conv = np.sqrt(rr) <= tol * bn
    zero = bn == 0.0
    x[zero] = 0.0

    def done(it):
        res = float(np.max(np.where(zero, 0.0, np.sqrt(rr) / np.where(zero, 1.0, bn))))
        return (x[0] if one else x), it, res

    if np.all(conv):
        return done(0)
    rhat = r.copy()
    rho = rr.copy()
    alpha = np.ones_like(rho)
    omega = np.ones_like(rho)
    rho_old = np.ones_like(rho)
    v = np.zeros_like(b2)
    p = np.zeros_like(b2)
    with np.errstate(divide="ignore", invalid="ignore"):
        for it in range(1, maxiter + 1):
            act = ~conv
            beta = np.where(act & (it > 1), (rho / rho_old) * (alpha / omega), 0.0)
            p = r + beta[:, None] * (p - omega[:, None] * v)
            ph = prec(p)
            v = matvec(ph)
            (rv,) = dots([(rhat, v)])
            alpha = np.where(act & (rv != 0), rho / rv, 0.0)
            s = r - alpha[:, None] * v
            sh = prec(s)
            t = matvec(sh)
            ts, tt = dots([(t, s), (t, t)])
            omega = np.where(act & (tt > 0), ts / tt, 0.0)
            x += alpha[:, None] * ph + omega[:, None] * sh
            r = s - omega[:, None] * t
            rhr, rr = dots([(rhat, r), (r, r)])
            rho_old, rho = rho, rhr
            conv |= np.sqrt(rr) <= tol * bn
            if np.all(conv):
                return done(it)
    raise RuntimeError(f"BiCGSTAB did not reach {tol:g} in {maxiter} iterations "
                       f"(relative residual {float(np.max(np.sqrt(rr) / bn)):.3e})")


class FFTModePreconditioner:
    """Exact inverse of an axially shift-invariant operator: FFT + one sparse LU per mode."""

    def __init__(self, c_minus: sp.csr_matrix, c_zero: sp.csr_matrix, c_plus: sp.csr_matrix,
                 n_axial: int, singular: bool, exchange=None):
        self.n = n_axial
        self.m = c_zero.shape[0]
        self.singular = singular
        # the modes are shared out over the ranks (mode k on rank k mod size); each rank
        # factorizes and solves only its own, and one gather assembles the spectrum
        self.ex = exchange
        rank, size = (0, 1) if exchange is None else (exchange.rank, exchange.size)
        #: the modes each rank solves, by rank
        self.owner = [list(range(r, n_axial // 2 + 1, size)) for r in range(size)]
        self.mine = self.owner[rank]
        self.lu = {}
        for k in self.mine:
            kap = 2.0 * np.pi * k / n_axial
            if k == 0:
                a0 = (c_minus + c_zero + c_plus).tocsr()
                if singular:
                    one = sp.csr_matrix(np.ones((self.m, 1)))
                    a0 = sp.bmat([[a0, one], [one.T, None]])
                self.lu[k] = spla.splu(a0.tocsc())
            elif 2 * k == n_axial:
                self.lu[k] = spla.splu((c_zero - c_plus - c_minus).tocsc())
            else:
                mk = (c_zero.astype(complex) + np.exp(1j * kap) * c_plus
                      + np.exp(-1j * kap) * c_minus)
                self.lu[k] = spla.splu(mk.tocsc())

    def apply(self, r: np.ndarray) -> np.ndarray:
        """M^{-1} r for a global residual ``r`` (n_axial, m) or (n_axial, nsys, m)."""
        rh = np.fft.rfft(r, axis=0)
        yh = np.zeros_like(rh)
        for k, lu in self.lu.items():
            rk = rh[k].T  # (m,) or (m, nsys): several right-hand sides in one solve
            if k == 0:
                if self.singular:
                    pad = np.zeros((1,) + rk.shape[1:])
                    yh[0] = lu.solve(np.ascontiguousarray(
                        np.concatenate([rk.real, pad]))).T[..., :-1]
                else:
                    yh[0] = lu.solve(np.ascontiguousarray(rk.real)).T
            elif 2 * k == self.n:
                yh[k] = lu.solve(np.ascontiguousarray(rk.real)).T
            else:
                yh[k] = lu.solve(np.ascontiguousarray(rk)).T
        if self.ex is not None and self.ex.size > 1:
            yh = self._share_modes(yh)
        return np.fft.irfft(yh, n=self.n, axis=0)

    def _share_modes(self, yh: np.ndarray) -> np.ndarray:
        """Every rank's solved modes on every rank: one gather of each rank's own modes,
        half the values (on two ranks) of a sum of the whole spectrum, and the same
        numbers (that sum added zeros)."""
        per = 2 * int(np.prod(yh.shape[1:]))   # float64 values a mode
        mine = np.ascontiguousarray(yh[self.mine]).view(np.float64)
        every = self.ex.allgather_parts(mine, [len(m) * per for m in self.owner])
        out = np.empty_like(yh)
        start = 0
        for modes in self.owner:
            n = len(modes) * per
            out[modes] = every[start:start + n].view(np.complex128).reshape(
                (len(modes),) + yh.shape[1:])
            start += n
        return out


def _identity_rows(mat: sp.csr_matrix, rows: np.ndarray, col_of_row: np.ndarray) -> sp.csr_matrix:
    """Replace ``rows`` of ``mat`` by unit rows with the 1 in column ``col_of_row``."""
    keep = np.ones(mat.shape[0])
    keep[rows] = 0.0
    unit = sp.csr_matrix((np.ones(rows.size), (rows, col_of_row)), shape=mat.shape)
    return (sp.diags(keep) @ mat + unit).tocsr()


def build_fft_preconditioner(exchange: HaloExchange, cfm: np.ndarray, i0: int, i1: int,
                             diag: np.ndarray | None, dirichlet: np.ndarray | None,
                             singular: bool) -> FFTModePreconditioner:
    """FFT-mode preconditioner of D G(C) + diag(d) with C, d averaged along the axis.

    The averaged coefficients are assembled on a 5-slice periodic mini-block (3 owned
    slices and one halo slice each side); the middle slice's couplings to its three
    neighbours give C_{-1}, C_0, C_{+1}.
    """
    exchange = exchange.block  # per grid block: its own axis and section
    nj, nk = cfm.shape[3:]
    avg = exchange.sum(cfm[:, :, i0:i1].sum(axis=2)) / exchange.ni_global
    mini = np.ascontiguousarray(np.repeat(avg[:, :, None], 5, axis=2))
    mdiag = None
    if diag is not None:
        dav = exchange.sum(diag[i0:i1].sum(axis=0)) / exchange.ni_global
        mdiag = np.repeat(dav[None], 5, axis=0)
    gm = assemble_face_gradient(mini, 1, 4)
    km = AxialOperator._assemble((5, nj, nk), gm, 1, 4, mdiag, dirichlet)
    m = nj * nk
    mid = km[m:2 * m]  # rows of the middle owned slice (array slice 2)
    blocks = [mid[:, s * m:(s + 1) * m] for s in (1, 2, 3)]
    return FFTModePreconditioner(blocks[0], blocks[1], blocks[2], exchange.ni_global,
                                 singular, exchange)


class ReferencePreconditioner:
    """The inter-block stage of the pressure preconditioner across non-matching interfaces.

    No single FFT spans blocks of different sections. Block Jacobi (each block's own
    FFT-mode preconditioner) treats every block as if it were periodic by itself, so it
    misses the coupling across the interfaces. This stage supplies it as a two-level
    method would: the operator is re-discretized on one reference lattice along the
    whole axis (the coarsest block's section, ``exchange.reference``; Phi interpolated
    to it), where the axially averaged operator is shift-invariant and its FFT-mode
    preconditioner M_ref applies, and the correction is P M_ref^{-1} P^T r, P the
    local-cubic interpolation from the reference section to this block's (P^T carries the
    residual, a sum over dual cells, and keeps its total). On the coarsest block P = I.
    Measured (``mpi_check --interface-check``): 5-8 iterations, flat under refinement;
    block Jacobi alone took 21 -> 40, and the finest section as reference failed on three
    blocks (the coarse blocks' grid-scale modes are not represented on a finer lattice
    the way their own operator sees them).
    """

    def __init__(self, exchange: HaloExchange, liquid_fraction: np.ndarray, singular: bool):
        ref = exchange.reference
        rg = ref.grid
        self.ex = exchange.whole
        self.rgrid = rg
        self.prolong = ref.from_ref
        self.restrict = ref.from_ref.T.tocsr()
        i0, i1 = rg.halo, rg.halo + rg.ni
        on_ref = _apply_section(ref.to_ref,
                                liquid_fraction.reshape(liquid_fraction.shape[0], -1))
        cfm = np.zeros((3, 3) + rg.shape)
        face_metric(rg.s_x, rg.xi_x, np.ascontiguousarray(on_ref.reshape(rg.shape)), rg.wj,
                    rg.wk, i0, i1, cfm)
        self.fft = build_fft_preconditioner(self.ex, cfm, i0, i1, None, None, singular)

    def apply(self, r: np.ndarray) -> np.ndarray:
        """P M_ref^{-1} P^T r for owned residuals, flat (n,) or (nsys, n)."""
        lead = r.shape[:-1]
        ni = self.rgrid.ni
        r_ref = _apply_section(self.restrict, r.reshape(lead + (ni, -1)))
        y_ref = apply_axial_precond(self.fft, self.ex, self.rgrid,
                                    np.ascontiguousarray(r_ref).reshape(lead + (-1,)))
        y = _apply_section(self.prolong, y_ref.reshape(lead + (ni, -1)))
        return np.ascontiguousarray(y).reshape(r.shape)


def _apply_section(w, a: np.ndarray) -> np.ndarray:
    """Apply a (m_out, m_in) section matrix along the last axis of ``a`` (..., m_in)."""
    flat = a.reshape(-1, a.shape[-1])
    return np.asarray((w @ flat.T).T).reshape(a.shape[:-1] + (w.shape[0],))


class AxialOperator:
    """K = D G(C) + diag(d) on one axial block, Dirichlet rows optional.

    Parameters
    ----------
    grid : block geometry (halo >= 1).
    exchange : halo/reduction interface.
    cfm : (3, 3, NI, nj, nk) face coefficients.
    diag : optional (NI, nj, nk) diagonal added on owned rows.
    dirichlet : optional (nj, nk) bool mask of section nodes whose rows are identity.
    singular : the operator has constant null vectors (mode 0 bordered).
    precond : optional preconditioner to reuse instead of factorizing a new one.
    """

    def __init__(self, grid: FluidGrid, exchange: HaloExchange, cfm: np.ndarray,
                 diag: np.ndarray | None = None, dirichlet: np.ndarray | None = None,
                 singular: bool = False, precond: FFTModePreconditioner | None = None,
                 reference: ReferencePreconditioner | None = None):
        self.grid = grid
        self.ex = exchange
        self.shape = grid.shape
        self.i0, self.i1 = grid.halo, grid.halo + grid.ni
        self.nown = grid.ni * self.shape[1] * self.shape[2]
        self.G = assemble_face_gradient(cfm, self.i0, self.i1)
        self.K = self._assemble(self.shape, self.G, self.i0, self.i1, diag, dirichlet)
        # a preconditioner of an earlier, similar operator may be reused (the Krylov
        # iteration absorbs the difference); None builds the exact one for these C, d
        self.precond = precond or self._build_precond(cfm, diag, dirichlet, singular)
        self.reference = reference
        self._work = np.zeros(self.shape)
        if exchange.interfaces:
            self._interface_rows(dirichlet)

    @staticmethod
    def _assemble(shape, g, i0, i1, diag, dirichlet):
        k = (assemble_divergence(shape, i0, i1) @ g).tocsr()
        nj, nk = shape[1:]
        nsec = nj * nk
        if diag is not None:
            rows = np.arange(k.shape[0])
            cols = rows + i0 * nsec
            k = (k + sp.csr_matrix((diag[i0:i1].ravel(), (rows, cols)), shape=k.shape)).tocsr()
        if dirichlet is not None:
            sec = np.flatnonzero(dirichlet.ravel())
            rows = (np.arange(i1 - i0)[:, None] * nsec + sec[None, :]).ravel()
            k = _identity_rows(k, rows, rows + i0 * nsec)
        return k

    def _interface_rows(self, dirichlet: np.ndarray | None) -> None:
        """Row sums of G over the first and last axial faces, for the flux matching.

        K x then becomes D (G x)' with (G x)' the fluxes made single-valued across
        interfaces (``operators.match_interface_flux``): the correction on the last
        face only changes the rows of the last owned layer, by share * mismatch.
        """
        nsec = self.shape[1] * self.shape[2]
        face = np.arange(nsec)
        self._g_first = np.asarray(self.G[(self.i0 - 1) * nsec + face].sum(axis=0)).ravel()
        self._g_last = np.asarray(self.G[(self.i1 - 1) * nsec + face].sum(axis=0)).ravel()
        share = axial_face_share(self.grid, self.i1 - 1)
        if dirichlet is not None:
            share = np.where(dirichlet, 0.0, share)
            share /= share.sum()
        self._share = share.ravel()

    def _apply(self, w: np.ndarray) -> np.ndarray:
        y = self.K @ w
        if self.ex.interfaces:
            right = self.ex.interface_totals(float(self._g_first @ w))
            if right is not None:
                y[-self._share.size:] += self._share * (float(right) - float(self._g_last @ w))
        return y

    def _build_precond(self, cfm, diag, dirichlet, singular) -> FFTModePreconditioner:
        return build_fft_preconditioner(self.ex, cfm, self.i0, self.i1, diag, dirichlet,
                                        singular)

    def full(self, x: np.ndarray) -> np.ndarray:
        """Owned values (flat) placed in a halo-filled work array (NI, nj, nk)."""
        w = self._work
        w[self.i0:self.i1] = x.reshape((self.grid.ni,) + self.shape[1:])
        self.ex.fill(w)
        return w

    def matvec(self, x: np.ndarray) -> np.ndarray:
        """K x for owned values ``x`` (flat, or (nsys, n) row by row)."""
        if x.ndim == 2:
            return np.stack([self._apply(self.full(xi).ravel()) for xi in x])
        return self._apply(self.full(x).ravel())

    def prec(self, r: np.ndarray) -> np.ndarray:
        """Preconditioner applied to owned residual values (flat or (nsys, n)).

        Across non-matching interfaces, two stages: block Jacobi (each grid block's
        FFT-mode preconditioner of its own, axially periodic operator), then the
        inter-block coupling on the reference lattice (:class:`ReferencePreconditioner`)
        applied to the residual block Jacobi leaves.
        """
        y = apply_axial_precond(self.precond, self.ex, self.grid, r)
        if self.reference is not None:
            y = y + self.reference.apply(r - self.matvec(y))
        return y

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        """Global dot product."""
        return float(global_dots(self.ex)([(a, b)])[0])

    def solve(self, b: np.ndarray, tol: float, maxiter: int,
              x0: np.ndarray | None = None) -> tuple[np.ndarray, int, float]:
        """BiCGSTAB on K x = b (owned, flat)."""
        return bicgstab(self.matvec, self.prec, np.asarray(b, float).ravel(),
                        global_dots(self.ex), tol, maxiter, x0)


def apply_axial_precond(precond: FFTModePreconditioner, exchange: HaloExchange, grid: FluidGrid,
                        r: np.ndarray) -> np.ndarray:
    """Gather owned residuals (flat (n,) or (nsys, n)) along the axis, apply, take own.

    With several grid blocks (non-matching interfaces) this is block Jacobi: each block
    applies the preconditioner of its own axially periodic operator.
    """
    exchange = exchange.block
    nj, nk = grid.shape[1:]
    m = nj * nk
    if r.ndim == 1:
        glob = exchange.gather(r.reshape(grid.ni, m))
        y = precond.apply(glob)
        off = exchange.i_offset
        return np.ascontiguousarray(y[off:off + grid.ni]).ravel()
    nsys = r.shape[0]
    loc = np.ascontiguousarray(np.moveaxis(r.reshape(nsys, grid.ni, m), 0, 1))
    y = precond.apply(exchange.gather(loc))
    off = exchange.i_offset
    return np.ascontiguousarray(np.moveaxis(y[off:off + grid.ni], 1, 0)).reshape(nsys, -1)
