"""Log-law wall functions (Launder & Spalding 1974) for the vertex-centred grid.

Wall nodes lie on the wall (u = 0). For the first interior node P at wall distance y_P
(measured along the wall normal from the wall node of the same grid line), with
u_k = C_mu^{1/4} k_P^{1/2} and y* = u_k y_P / nu:

    tau_w / rho = nu_w |u_t,P| / y_P,     nu_w = kappa u_k y_P / ln(E y*)   (y* > 11.225)
                                          nu_w = nu                          (otherwise),

imposed on P as an implicit wall drag: the dual face between the wall node and P carries
no viscous flux (its face viscosity is set to zero) and P's momentum balance gets the
linear friction term -Phi_f nu_w A_w u_P / y_P (A_w the dual wall-face area), i.e. the
wall shear with the direction of the velocity at P. Imposing it through the face
viscosity instead would give the stress nu_w u_P |grad xi|_face, which differs from
nu_w u_P / y_P by the metric of the stretched first cell.
In P's k equation the wall face is adiabatic and the production is
P_k = (tau_w/rho) u_k / (kappa y_P) on both branches of y* (as the standard wall functions
are usually implemented: only the stress switches to the laminar law); epsilon at P is
fixed to C_mu^{3/4} k_P^{3/2} / (kappa y_P). A node next to two walls (square corner)
takes P_k and epsilon from the nearer wall and the shear of each wall through its own
face.

Switching P_k off below y* = 11.225 made the steady state depend on the start: y* is
built from k_P, so a P node with low k gets no production and keeps its low k. On the
pipe grids the P nodes next to the four corner-derived wall points lie at y+ ~ 5, and
the 16-cell turbulent pipe at Re 2e4 settled with 8 of its 60 P nodes laminar from the
1/7-power-law start and none from a log-law start (f 0.02388 against 0.02415); at 28
cells the 1/7 start kept drifting (f 0.0255 after 6 relaxation times, 0.0274 after a
run to 1e-6 per relaxation time or at most 40 of them).
With P_k on both branches both starts give the same state (f 0.02415 at 16 cells,
0.02550 at 28 cells, converged to 1e-6 per relaxation time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import FluidGrid
from .turbulence import KEpsilonConstants

Y_STAR_LAMINAR = 11.225  # intersection of u+ = y+ and the log law for kappa 0.41, E 9.8


def _strip(a: np.ndarray, m: int, idx: int) -> np.ndarray:
    """View of ``a[..., :, idx, :]`` (m = 1) or ``a[..., :, :, idx]`` (m = 2)."""
    return a[..., :, idx, :] if m == 1 else a[..., :, :, idx]


@dataclass(frozen=True, eq=False)
class WallSide:
    """One of the four walls of the cross-section."""

    m: int           # transverse direction normal to the wall (1 or 2)
    face: int        # index of the dual face between wall node and P
    wall: int        # index of the wall nodes
    p: int           # index of the first interior nodes
    y: np.ndarray    # (NI, n_other) wall distance of P [m]
    area: np.ndarray  # (NI, n_other) dual wall-face area [m^2]
    n: np.ndarray    # (3, NI, n_other) unit normal into the fluid
    inner: np.ndarray  # (n_other,) True where P is an interior node along the wall


class WallFunctions:
    """Geometry and per-step evaluation of the wall functions of one block."""

    def __init__(self, grid: FluidGrid, nu: float, const: KEpsilonConstants):
        self.nu = nu
        self.c = const
        nj, nk = grid.shape[1:]
        self.sides: list[WallSide] = []
        for m, n_m in ((1, nj), (2, nk)):
            for wall, p, face, sign in ((0, 1, 0, 1.0), (n_m - 1, n_m - 2, n_m - 2, -1.0)):
                grad = _strip(grid.s_x[m], m, wall)           # (3, NI, n_other)
                nrm = sign * grad / np.linalg.norm(grad, axis=0)
                dx = _strip(grid.x, m, p) - _strip(grid.x, m, wall)
                y = np.abs((dx * nrm).sum(axis=0))
                # dual face area: face-averaged |J grad xi^m| times the face weight
                sf = 0.5 * (_strip(grid.s_x[m], m, wall) + _strip(grid.s_x[m], m, p))
                wgt = grid.wk if m == 1 else grid.wj
                area = np.linalg.norm(sf, axis=0) * wgt[None, :]
                n_other = y.shape[1]
                inner = np.zeros(n_other, bool)
                inner[1:-1] = True
                self.sides.append(WallSide(m, face, wall, p, y, area, nrm, inner))
        # nearest wall of every first-interior node
        shape = grid.shape
        self.ymin = np.full(shape, np.inf)
        self.owner = np.full(shape, -1, dtype=int)
        for s_id, s in enumerate(self.sides):
            ys = _strip(self.ymin, s.m, s.p)
            ow = _strip(self.owner, s.m, s.p)
            closer = (s.y < ys) & s.inner[None, :]
            ys[closer] = s.y[closer]
            ow[closer] = s_id
        self.is_p = self.owner >= 0

    def apply(self, u: np.ndarray, k: np.ndarray, mu_face: np.ndarray,
              liquid_fraction_face: np.ndarray):
        """Wall drag coefficients, P-node production and epsilon.

        Parameters
        ----------
        u : (3, NI, nj, nk) velocity; k : (NI, nj, nk) turbulent kinetic energy.
        mu_face : (3, NI, nj, nk) face values of Phi nu_eff; set to zero on wall faces.
        liquid_fraction_face : (3, NI, nj, nk) face values of Phi.

        Returns
        -------
        drag : (NI, nj, nk) sum over walls of Phi_f nu_w A_w / y_P [m^3/s] on P nodes;
        prod, eps_p : (NI, nj, nk) production and epsilon [m^2/s^3] on P nodes;
        tau : per side (NI, n_other) wall shear stress / rho [m^2/s^2].
        """
        c = self.c
        prod = np.zeros(k.shape)
        eps_p = np.zeros(k.shape)
        drag = np.zeros(k.shape)
        taus = []
        cmu4 = c.c_mu**0.25
        for s_id, s in enumerate(self.sides):
            up = _strip(u, s.m, s.p)
            un = (up * s.n).sum(axis=0)
            ut = np.sqrt(np.maximum((up * up).sum(axis=0) - un * un, 0.0))
            kp = np.maximum(_strip(k, s.m, s.p), c.k_min)
            uk = cmu4 * np.sqrt(kp)
            ystar = uk * s.y / self.nu
            turb = ystar > Y_STAR_LAMINAR
            nu_w = np.where(turb, c.kappa * uk * s.y / np.log(c.e_wall * np.maximum(ystar, 1.0)),
                            self.nu)
            face_mu = _strip(mu_face[s.m], s.m, s.face)
            face_mu[:, s.inner] = 0.0
            coef = _strip(liquid_fraction_face[s.m], s.m, s.face) * nu_w * s.area / s.y
            _strip(drag, s.m, s.p)[:, s.inner] += coef[:, s.inner]
            tau = nu_w * ut / s.y
            taus.append(tau)
            mine = _strip(self.owner, s.m, s.p) == s_id
            pk = tau * uk / (c.kappa * s.y)  # both branches (module docstring)
            ep = c.c_mu**0.75 * kp**1.5 / (c.kappa * s.y)
            _strip(prod, s.m, s.p)[mine] = pk[mine]
            _strip(eps_p, s.m, s.p)[mine] = ep[mine]
        return drag, prod, eps_p, taus

    def lumped_volume(self, liquid_volume: np.ndarray) -> np.ndarray:
        """Phi V with the wall nodes' half cells lumped onto their P nodes.

        With wall functions the first interior node stands for the fluid from the wall to
        its upper dual face: the wall half cell (which holds u = 0 on this grid) would
        otherwise receive the body force without transmitting it, and the steady wall
        friction would balance only F times the volume off the wall layer.
        """
        out = liquid_volume.copy()
        for s in self.sides:
            dst = _strip(out, s.m, s.p)
            src = _strip(liquid_volume, s.m, s.wall)
            dst[:, s.inner] += src[:, s.inner]
        return out

    def k_wall_faces(self, mu_k: np.ndarray) -> None:
        """Make the wall faces adiabatic for k (zero flux) in place on ``mu_k``."""
        for s in self.sides:
            _strip(mu_k[s.m], s.m, s.face)[:] = 0.0
