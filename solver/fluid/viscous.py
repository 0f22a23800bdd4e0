"""Viscous stress and scalar diffusion with the full metric tensor.

Momentum (per unit liquid volume, divided by Phi):

    (1 / Phi) div[ Phi nu_eff (grad u + grad u^T) ]
        ~ 1 / (Phi V) sum_faces  mu_f  <J dxi^m/dx_b>_f (G_ab + G_ba),
    G_ab = sum_n (du_a/dxi^n)_f <dxi^n/dx_b>_f,

with mu_f = Phi_f nu_eff,f on the face (averaged from nodes; wall functions override the
faces next to walls), (du/dxi^n)_f compact for n = m and the average of the two nodal
central differences for n != m. All non-orthogonal (cross-derivative) terms are kept; the
transpose term is kept although it vanishes for constant nu in incompressible flow,
because nu_t varies.

Scalars (k, epsilon): (1 / (Phi V)) sum_faces mu_f sum_n C^{mn}_f (df/dxi^n)_f with
C^{mn}_f = w <J dxi^m/dx_a>_f <dxi^n/dx_a>_f (``operators.face_metric`` with coef = 1).

Wall nodes (transverse index 0 or n-1) are not updated by these kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from .operators import dnode, face_exists, face_neighbour, face_weight

if TYPE_CHECKING:
    from solver.parallel.halo import HaloExchange


@njit(cache=True)
def velocity_gradients(u: np.ndarray, i_lo: int, i_hi: int, out: np.ndarray) -> None:
    """``out[a, n]`` (3, 3, NI, nj, nk) = du_a/dxi^n at nodes of rows i_lo..i_hi-1."""
    _, _, nj, nk = u.shape
    for a in range(3):
        ua = u[a]
        for i in range(i_lo, i_hi):
            for j in range(nj):
                for k in range(nk):
                    for n in range(3):
                        out[a, n, i, j, k] = dnode(ua, n, i, j, k)


@njit(cache=True)
def face_average(f: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Arithmetic face averages ``out[m]`` (3, NI, nj, nk) of a nodal field (NI, nj, nk)."""
    ni, nj, nk = f.shape
    out[:] = 0.0
    for i in range(i0 - 1, i1):
        for j in range(nj):
            for k in range(nk):
                out[0, i, j, k] = 0.5 * (f[i, j, k] + f[i + 1, j, k])
                if j < nj - 1:
                    out[1, i, j, k] = 0.5 * (f[i, j, k] + f[i, j + 1, k])
                if k < nk - 1:
                    out[2, i, j, k] = 0.5 * (f[i, j, k] + f[i, j, k + 1])


@njit(cache=True)
def viscous_divergence(u: np.ndarray, du: np.ndarray, s_x: np.ndarray, xi_x: np.ndarray,
                       mu_f: np.ndarray, wj: np.ndarray, wk: np.ndarray, i0: int, i1: int,
                       out: np.ndarray) -> None:
    """Integrated viscous force on each dual cell, ``out`` (3, NI, nj, nk) [m^4/s^2].

    ``du`` from :func:`velocity_gradients` on rows i0-1..i1; ``mu_f`` (3, NI, nj, nk) the
    face values of Phi nu_eff [m^2/s]. Only interior (non-wall) nodes of rows i0..i1-1
    receive contributions.
    """
    _, ni, nj, nk = u.shape
    out[:] = 0.0
    dfa = np.empty((3, 3))
    xif = np.empty((3, 3))
    sf = np.empty(3)
    for m in range(3):
        lo = i0 - 1 if m == 0 else i0
        for i in range(lo, i1):
            for j in range(nj):
                for k in range(nk):
                    if not face_exists(m, i, j, k, ni, nj, nk):
                        continue
                    i2, j2, k2 = face_neighbour(m, i, j, k)
                    mu = mu_f[m, i, j, k]
                    if mu == 0.0:
                        continue
                    for a in range(3):
                        for n in range(3):
                            if n == m:
                                dfa[a, n] = u[a, i2, j2, k2] - u[a, i, j, k]
                            else:
                                dfa[a, n] = 0.5 * (du[a, n, i, j, k] + du[a, n, i2, j2, k2])
                            xif[n, a] = 0.5 * (xi_x[n, a, i, j, k] + xi_x[n, a, i2, j2, k2])
                        sf[a] = 0.5 * (s_x[m, a, i, j, k] + s_x[m, a, i2, j2, k2])
                    w = face_weight(m, j, k, wj, wk) * mu
                    for a in range(3):
                        fl = 0.0
                        for b in range(3):
                            gab = 0.0
                            gba = 0.0
                            for n in range(3):
                                gab += dfa[a, n] * xif[n, b]
                                gba += dfa[b, n] * xif[n, a]
                            fl += (gab + gba) * sf[b]
                        fl *= w
                        if i >= i0 and 0 < j < nj - 1 and 0 < k < nk - 1:
                            out[a, i, j, k] += fl
                        if i2 < i1 and 0 < j2 < nj - 1 and 0 < k2 < nk - 1:
                            out[a, i2, j2, k2] -= fl


@njit(cache=True)
def scalar_diffusion(f: np.ndarray, cg: np.ndarray, mu_f: np.ndarray, i0: int, i1: int,
                     out: np.ndarray) -> None:
    """Integrated diffusive flux balance of a scalar, ``out`` (NI, nj, nk).

    ``cg`` (3, 3, NI, nj, nk) the face coefficients C^{mn}_f (weights included),
    ``mu_f`` (3, NI, nj, nk) face diffusivities Phi_f nu_f [m^2/s]; a zero ``mu_f`` makes a
    face adiabatic (zero flux, used at walls for k).
    """
    ni, nj, nk = f.shape
    out[:] = 0.0
    for m in range(3):
        lo = i0 - 1 if m == 0 else i0
        for i in range(lo, i1):
            for j in range(nj):
                for k in range(nk):
                    if not face_exists(m, i, j, k, ni, nj, nk):
                        continue
                    mu = mu_f[m, i, j, k]
                    if mu == 0.0:
                        continue
                    i2, j2, k2 = face_neighbour(m, i, j, k)
                    fl = 0.0
                    for n in range(3):
                        if n == m:
                            d = f[i2, j2, k2] - f[i, j, k]
                        else:
                            d = 0.5 * (dnode(f, n, i, j, k) + dnode(f, n, i2, j2, k2))
                        fl += cg[m, n, i, j, k] * d
                    fl *= mu
                    if i >= i0 and 0 < j < nj - 1 and 0 < k < nk - 1:
                        out[i, j, k] += fl
                    if i2 < i1 and 0 < j2 < nj - 1 and 0 < k2 < nk - 1:
                        out[i2, j2, k2] -= fl


def node_sums(face: np.ndarray) -> np.ndarray:
    """(NI, nj, nk) the sum over each node's six faces of a face quantity ``face``
    (3, NI, nj, nk), face (m, i, j, k) joining node (i, j, k) to its +1 neighbour along m."""
    tot = face.sum(axis=0)
    tot[1:] += face[0, :-1]
    tot[:, 1:] += face[1, :, :-1]
    tot[:, :, 1:] += face[2, :, :, :-1]
    return tot


def diffusion_stable_dt(cg: np.ndarray, mu_f: np.ndarray, liquid_volume: np.ndarray) -> float:
    """Largest explicit step for the diffusion operator (Gershgorin bound, RK2 limit 2).

    Parameters
    ----------
    cg : (3, 3, NI, nj, nk) face coefficients.
    mu_f : (3, NI, nj, nk) face diffusivities.
    liquid_volume : (NI, nj, nk) Phi V of the nodes (only interior entries are used).
    """
    # Row sum of |coefficients| of the 2D/3D stencil: each face adds ~ 2 mu (|C^mm| +
    # sum_n |C^mn|) to its two nodes.
    tot = node_sums(np.abs(cg).sum(axis=1) * mu_f)
    inner = tot[:, 1:-1, 1:-1] / liquid_volume[:, 1:-1, 1:-1]
    lam = 2.0 * float(inner.max())
    return np.inf if lam == 0.0 else 2.0 / lam


#: A diffusion number (:attr:`ImplicitDiffusion.diffusion_number`) below which a
#: diffusion solve can be preconditioned by its diagonal (``jacobi_below``; off by
#: default, docs/fluid.md "The diagonal preconditioner"). On the reference case's grid
#: (k-epsilon, dt = 0.9 ms, Phi = 1) the diagonal takes 2.2 BiCGSTAB iterations a solve
#: where the FFT-mode preconditioner took 1.8, and the liquid step 0.55-0.65 of the time.
JACOBI_BELOW = 0.5


class JacobiPreconditioner:
    """The inverse diagonal of an operator (owned nodes, flattened), applied pointwise."""

    def __init__(self, inverse_diagonal: np.ndarray):
        self.inverse_diagonal = inverse_diagonal

    def apply(self, r: np.ndarray) -> np.ndarray:
        """r (n,) or (nsys, n) times the inverse diagonal."""
        return r * self.inverse_diagonal


class ImplicitDiffusion:
    """Theta-scheme diffusion solve for one diffusivity field (matrix-free).

        (Phi V + dt c_d - theta dt L) f^{new} = Phi V f* + (1 - theta) dt L f* + dt S,

    L the integrated Laplacian part (``scalar_diffusion``) with face diffusivities
    ``mu_f``, c_d an optional implicit linear drag (wall functions); wall nodes are
    Dirichlet rows (f^{new} = the given wall value). Solved by BiCGSTAB whose products
    call the ``scalar_diffusion`` kernel directly (no matrix is assembled), with the
    FFT-mode preconditioner of the axially averaged operator (``krylov``), exact when the
    coefficients do not vary along the axis.

    Parameters
    ----------
    grid, exchange : block geometry and halo exchanger.
    cg : (3, 3, NI, nj, nk) face metric coefficients (weights included).
    mu_f : (3, NI, nj, nk) face diffusivities Phi_f nu_f [m^2/s].
    liquid_volume : (NI, nj, nk) Phi V [m^3].
    theta : implicitness (1/2 Crank-Nicolson, 1 backward Euler).
    dt : time step [s].
    drag : optional (NI, nj, nk) implicit linear drag coefficient [m^3/s].
    precond : optional FFT-mode preconditioner of an earlier operator to reuse.
    jacobi_below : the diffusion number below which the diagonal preconditions the solve
        instead (0, the default: never; :data:`JACOBI_BELOW` is the value measured).
    """

    def __init__(self, grid, exchange: HaloExchange, cg: np.ndarray, mu_f: np.ndarray,
                 liquid_volume: np.ndarray,
                 theta: float, dt: float, tol: float = 1e-10, maxiter: int = 100,
                 drag: np.ndarray | None = None, precond=None,
                 jacobi_below: float = 0.0):
        self.grid = grid
        self.ex = exchange
        self.cg = cg
        self.mu_f = np.ascontiguousarray(mu_f)
        self.liquid_volume = liquid_volume
        self.theta = theta
        self.dt = dt
        self.tol = tol
        self.maxiter = maxiter
        self.diag = liquid_volume if drag is None else liquid_volume + dt * drag
        self.wall = ~grid.interior_mask()
        self.i0, self.i1 = grid.halo, grid.halo + grid.ni
        #: the operator's largest off-diagonal row sum over its diagonal (balance rows,
        #: all ranks), worked out only when the diagonal may precondition (jacobi_below > 0)
        self.diffusion_number = None
        if jacobi_below > 0.0:
            diagonal = self._diagonal()
            self.diffusion_number = self._diffusion_number(diagonal)
        if self.diffusion_number is not None and self.diffusion_number < jacobi_below:
            # diagonally dominant: BiCGSTAB converges in a few iterations on the diagonal
            # alone, and the FFT-mode preconditioner's factorizations and mode solves
            # (most of a k-epsilon step on a small grid) buy nothing
            owned = diagonal[self.i0:self.i1].copy()
            owned[:, self.wall] = 1.0  # wall rows are the identity
            inverse = 1.0 / owned
            self.reused = False
            self.precond = JacobiPreconditioner(inverse.ravel())
        else:
            if isinstance(precond, JacobiPreconditioner):
                precond = None
            #: True while the preconditioner is one reused from an earlier operator
            self.reused = precond is not None
            self.precond = precond if precond is not None else self._build_precond()
        self._work = np.zeros((1,) + grid.shape)
        self._lap = np.zeros(grid.shape)
        self.iterations = 0

    def _build_precond(self):
        from .krylov import build_fft_preconditioner

        cfm = np.ascontiguousarray(-self.theta * self.dt * self.cg * self.mu_f[:, None])
        return build_fft_preconditioner(self.ex, cfm, self.i0, self.i1, self.diag,
                                        self.wall, False)

    def _face_coefficients(self, absolute: bool) -> np.ndarray:
        """(3, NI, nj, nk) each face's coefficient mu_f C^{mm} (``absolute``: the sum of
        |C^{mn}| over n, a bound on every coupling the face makes) [m^3/s]."""
        c = np.abs(self.cg).sum(axis=1) if absolute else np.einsum("mm...->m...", self.cg)
        return c * self.mu_f

    def _diagonal(self) -> np.ndarray:
        """(NI, nj, nk) the operator's diagonal Phi V + dt c_d + theta dt sum_f mu_f C^{mm}
        [m^3] (the cross terms' central differences do not touch the node itself)."""
        return self.diag + self.theta * self.dt * node_sums(
            self._face_coefficients(absolute=False))

    def _diffusion_number(self, diagonal: np.ndarray) -> float:
        """max over balance rows of theta dt (off-diagonal |row sum|) / diagonal: a
        Gershgorin bound on how far the operator is from its diagonal."""
        # a face's couplings: mu C^{mm} to the neighbour across it, and per n != m four
        # nodes at mu |C^{mn}| / 4 (central differences on both sides)
        off = self.theta * self.dt * node_sums(self._face_coefficients(absolute=True))
        i0, i1 = self.i0, self.i1
        balance = np.broadcast_to(~self.wall, diagonal[i0:i1].shape)
        ratio = off[i0:i1][balance] / diagonal[i0:i1][balance]
        return self.ex.max(float(ratio.max()) if ratio.size else 0.0)

    @property
    def op(self):
        """Self, for callers that look for ``.op.precond``."""
        return self

    def laplacian(self, f: np.ndarray) -> np.ndarray:
        """Integrated L f (NI, nj, nk) of a halo-filled field; zero on wall nodes."""
        out = np.zeros(self.grid.shape)
        scalar_diffusion(np.ascontiguousarray(f), self.cg, self.mu_f, self.i0, self.i1, out)
        return out

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        g = self.grid
        nsys = x.shape[0]
        if self._work.shape[0] != nsys:
            self._work = np.zeros((nsys,) + g.shape)
        w = self._work
        w[:, self.i0:self.i1] = x.reshape((nsys, g.ni) + g.shape[1:])
        self.ex.fill(w)  # one exchange for all systems
        out = np.empty((nsys, g.ni) + g.shape[1:])
        for n in range(nsys):
            scalar_diffusion(w[n], self.cg, self.mu_f, self.i0, self.i1, self._lap)
            y = (self.diag * w[n] - self.theta * self.dt * self._lap)[self.i0:self.i1]
            y[:, self.wall] = w[n, self.i0:self.i1][:, self.wall]
            out[n] = y
        return out.reshape(nsys, -1)

    def _prec(self, r: np.ndarray) -> np.ndarray:
        from .krylov import apply_axial_precond

        if isinstance(self.precond, JacobiPreconditioner):
            return self.precond.apply(r)
        return apply_axial_precond(self.precond, self.ex, self.grid, r)

    def solve(self, f: np.ndarray, source: np.ndarray | None = None) -> np.ndarray:
        """New owned values (ni, nj, nk) from the halo-filled field ``f`` (NI, nj, nk) and
        the integrated explicit source ``source`` (NI, nj, nk) [f m^3 / s]; or, with a
        leading system axis on both, several fields at once (sharing the collectives)."""
        from .krylov import bicgstab, global_dots

        g = self.grid
        i0, i1 = self.i0, self.i1
        many = f.ndim == 4
        fs = f if many else f[None]
        src = None if source is None else (source if many else source[None])
        rhs = self.liquid_volume * fs
        if self.theta < 1.0:
            rhs = rhs + (1.0 - self.theta) * self.dt * np.stack([self.laplacian(v) for v in fs])
        if src is not None:
            rhs = rhs + self.dt * src
        rhs = rhs[:, i0:i1]
        # the residual is measured against the balance rows only: the wall rows hold
        # the field itself (f, not Phi V f: 10^7 times larger for k and epsilon), which
        # x0 already satisfies, and would otherwise make the tolerance meaningless
        scale = rhs.copy()
        scale[:, :, self.wall] = 0.0
        rhs[:, :, self.wall] = fs[:, i0:i1][:, :, self.wall]
        nsys = fs.shape[0]
        x0 = np.ascontiguousarray(fs[:, i0:i1]).reshape(nsys, -1)
        scale = scale.reshape(nsys, -1)
        try:
            x, it, _ = bicgstab(self._matvec, self._prec, rhs.reshape(nsys, -1),
                                global_dots(self.ex), self.tol, self.maxiter, x0, scale)
        except RuntimeError:
            if not self.reused and not isinstance(self.precond, JacobiPreconditioner):
                raise
            # a reused preconditioner has gone stale (Phi or nu_t moved on), or the
            # diagonal was not enough: build this operator's own FFT-mode preconditioner
            # and solve again; every rank fails together (global dots)
            self.precond = self._build_precond()
            self.reused = False
            x, it, _ = bicgstab(self._matvec, self._prec, rhs.reshape(nsys, -1),
                                global_dots(self.ex), self.tol, self.maxiter, x0, scale)
        self.iterations = max(self.iterations, it)
        out = x.reshape((nsys, g.ni) + g.shape[1:])
        return out if many else out[0]


@njit(cache=True)
def transpose_stress(du: np.ndarray, xi_x: np.ndarray, grad_mu: np.ndarray,
                     vol: np.ndarray, i0: int, i1: int, out: np.ndarray) -> None:
    """Integrated transpose-gradient stress, ``out`` (3, NI, nj, nk) [m^4/s^2].

    div(mu (grad u)^T)_a = d_b(mu du_b/dx_a) = mu d_a(div u) + (d_b mu)(du_b/dx_a); the
    first term vanishes by continuity (and, treated explicitly with dt >> h^2/nu, would
    amplify the non-solenoidal nodal modes), so only (grad mu) . (du/dx_a) is kept, a
    first-derivative, non-stiff term. ``grad_mu`` (3, NI, nj, nk) = grad(Phi nu_eff).
    """
    _, _, _, nj, nk = du.shape
    for i in range(i0, i1):
        for j in range(1, nj - 1):
            for k in range(1, nk - 1):
                for a in range(3):
                    t = 0.0
                    for b in range(3):
                        dba = 0.0
                        for n in range(3):
                            dba += du[b, n, i, j, k] * xi_x[n, a, i, j, k]
                        t += grad_mu[b, i, j, k] * dba
                    out[a, i, j, k] = vol[i, j, k] * t
