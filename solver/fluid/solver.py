"""State and time step of the liquid phase on one block.

One step t^n -> t^{n+1} (fractional step, pressure-free predictor; Zang, Street & Koseff
1994, with semi-Lagrangian advection):

1. dt from the CFL limit (or given); nu_t from k^n, eps^n.
2. Advection: u*, k*, eps* = local cubic of the old fields at the departure points (k and
   eps bound-preserving).
3. Diffusion and forces: Phi V (u - u*) / dt = theta L u + (1 - theta) L u* + T(u*) +
   Phi V F(t^{n+1/2}) + V R / rho, with L the Laplacian part of the viscous stress
   (implicit, Crank-Nicolson by default) and T = (grad Phi nu_eff) . (du/dx_a) the
   non-stiff remainder of the transpose-gradient stress (explicit, ``transpose_stress``);
   the same theta scheme for k and eps (backward Euler by default), then their sources.
4. Projection: face fluxes F* by momentum interpolation, A phi = [D F* + V (Phi^{n+1} -
   Phi^n) / dt] / dt with A = D G; F^{n+1} = F* - dt G phi satisfies the discrete
   volume-averaged continuity D F^{n+1} + V (Phi^{n+1} - Phi^n) / dt = 0 to the solver
   tolerance; nodes: u^{n+1} = u* - dt grad phi, p = rho phi.

Walls: no-slip (wall nodes u = 0) with, under k-epsilon, log-law wall functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from solver import reference

from .advection import advect, contravariant, departure_points
from .geometry import FluidGrid
from .operators import divergence, face_flux, face_metric, match_interface_flux, node_gradient
from .pressure import PressureConfig, PressureSolver
from .turbulence import (
    KEpsilonConstants,
    eddy_viscosity,
    limit_length_scale,
    source_update,
    source_update_damped,
    strain_rate_sq,
)
from .viscous import ImplicitDiffusion, face_average, transpose_stress, velocity_gradients
from .wall_functions import WallFunctions

Drive = Callable[[float], np.ndarray]

#: The terms of :meth:`FluidSolver.axial_momentum_terms`, in order.
MOMENTUM_TERMS = ("drive", "wall", "particles", "pressure", "transpose", "advection",
                  "viscous", "momentum_rate", "momentum_change_rate")

if TYPE_CHECKING:
    from solver.parallel.halo import HaloExchange


@dataclass(frozen=True)
class FluidConfig:
    """Physical and numerical parameters of the liquid phase.

    nu [m^2/s], rho [kg/m^3]; turbulence: "laminar" or "k-epsilon"; cfl: Courant number
    in lattice units per step (the semi-Lagrangian scheme allows > 1; the axial value is
    further limited by the halo); dt_max: upper bound of the step [s];
    diffusion_safety: fraction of the explicit stability limit used per sub-step;
    diffusion_jacobi_below: the diffusion number under which the implicit diffusion solves
    are preconditioned by their diagonal rather than the FFT-mode preconditioner (0, the
    default: never; ``viscous.JACOBI_BELOW`` = 0.5 is the value measured).
    """

    nu: float = reference.WATER_VISCOSITY
    rho: float = reference.WATER_DENSITY
    turbulence: str = "laminar"
    cfl: float = 1.0
    dt_max: float = np.inf
    theta: float = 0.5
    theta_turb: float = 1.0
    diffusion_refactor_every: int = 10
    diffusion_jacobi_below: float = 0.0
    trajectory_iterations: int = 2
    bounded_velocity: bool = False
    pressure: PressureConfig = field(default_factory=PressureConfig)
    kepsilon: KEpsilonConstants = field(default_factory=KEpsilonConstants)

    def __post_init__(self):
        if self.turbulence not in ("laminar", "k-epsilon"):
            raise ValueError(f"turbulence must be 'laminar' or 'k-epsilon', "
                             f"not {self.turbulence!r}")


@dataclass
class StepInfo:
    """Diagnostics of one step."""

    t: float
    dt: float
    pressure_iterations: int
    pressure_residual: float
    continuity_residual: float
    diffusion_iterations: int


def uniform_drive(force: Callable[[float], float]) -> Drive:
    """Axial body force F(t) e_x [m/s^2] from a scalar function of time."""
    return lambda t: np.array([force(t), 0.0, 0.0])


def oscillating_drive(u0: float, period: float, mean_gradient: float = 0.0,
                      gradient_ramp: Sequence[Sequence[float]] | None = None) -> Drive:
    """The reference-case drive F(t) = (G(t) + U0 omega cos(omega t)) e_x (docs/model.md §5).

    A plain function of time (no state), so the liquid and the particles, on any rank and
    after a restart, evaluate the same F(t).

    Parameters
    ----------
    u0 : bulk-velocity amplitude U0 [m/s] of the oscillation; for a plug flow the
        oscillating part gives the bulk velocity U0 sin(omega t). 0: no oscillation.
    period : oscillation period T [s] (omega = 2 pi / T); unused when ``u0`` is 0.
    mean_gradient : the steady part G [m/s^2], a body force per unit mass (the mean axial
        pressure gradient -dp/dx / rho_f). With ``u0`` = 0 the drive is steady, F = G e_x.
    gradient_ramp : instead of a constant G, a piecewise-linear G(t): (t_i [s], G_i
        [m/s^2]) points, times increasing; G is G_0 before t_0 and the last G_i after the
        last t_i. ``mean_gradient`` must then be 0.

    Returns
    -------
    Drive
        t [s] -> (3,) body force per unit mass [m/s^2].
    """
    if gradient_ramp is not None:
        if mean_gradient != 0.0:
            raise ValueError("give mean_gradient or gradient_ramp, not both")
        times, values = (np.array(c, dtype=np.float64) for c in zip(*gradient_ramp, strict=True))
        if len(times) < 2 or np.any(np.diff(times) <= 0.0):
            raise ValueError("gradient_ramp needs two or more points, times increasing")

        def mean(t: float) -> float:
            return float(np.interp(t, times, values))
    else:
        g = float(mean_gradient)

        def mean(t: float) -> float:
            return g
    if u0 == 0.0:
        return uniform_drive(mean)
    omega = 2.0 * np.pi / period
    return uniform_drive(lambda t: mean(t) + u0 * omega * np.cos(omega * t))


class FluidSolver:
    """Liquid phase on one block: state arrays and :meth:`step`.

    Parameters
    ----------
    grid : block metrics with axial halo (>= 3).
    exchange : halo exchanger (``solver.parallel.halo``).
    config : physics and numerics.
    drive : F(t) -> (3,) body force per unit mass [m/s^2].

    State (``(NI, nj, nk)`` scalars, ``(3, NI, nj, nk)`` vectors, halos filled):
    ``u`` [m/s], ``p`` [Pa], ``k`` [m^2/s^2], ``eps`` [m^2/s^3], ``liquid_fraction`` Phi,
    ``source`` R [N/m^3], ``t`` [s], ``flux`` F^{n+1} face volume fluxes [m^3/s];
    ``particle_drag`` K [kg/(m^3 s)] or None: a drag −K u^{n+1} the particles exert,
    taken implicitly in the momentum diffusion (set by the coupling each step).
    """

    def __init__(self, grid: FluidGrid, exchange: HaloExchange, config: FluidConfig | None = None,
                 drive: Drive | None = None):
        self.g = grid
        self.ex = exchange
        self.cfg = config or FluidConfig()
        self.drive = drive or (lambda t: np.zeros(3))
        if grid.halo < 3:
            raise ValueError("the semi-Lagrangian stencil needs an axial halo of >= 3")
        shp = grid.shape
        self.i0, self.i1 = grid.halo, grid.halo + grid.ni
        self.u = np.zeros((3,) + shp)
        self.p = np.zeros(shp)
        self.liquid_fraction = np.ones(shp)
        self.source = np.zeros((3,) + shp)
        self.particle_drag: np.ndarray | None = None
        c = self.cfg.kepsilon
        self.k = np.full(shp, 1e-8)
        self.eps = np.full(shp, 1e-8)
        self.nut = np.zeros(shp)
        self.t = 0.0
        self.flux = np.zeros((3,) + shp)
        #: (Φ, |u|) -> the rate D (1/s, the fields' shape) at which grains drain k and ε;
        #: set by the coupling (``coupling.turbulence_damping``), None: no such sink
        self.turbulence_damping: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
        #: Φ -> the largest turbulence length scale (m, the fields' shape; inf: none) the
        #: liquid's pores admit; set by the coupling (``coupling.turbulence_pore_limit``),
        #: None: no limit
        self.turbulence_length_limit: Callable[[np.ndarray], np.ndarray] | None = None
        self._uc_prev: np.ndarray | None = None
        self.turbulent = self.cfg.turbulence == "k-epsilon"
        self.walls = WallFunctions(grid, self.cfg.nu, c) if self.turbulent else None
        self.cg = np.zeros((3, 3) + shp)
        face_metric(grid.s_x, grid.xi_x, np.ones(shp), grid.wj, grid.wk, self.i0, self.i1,
                    self.cg)
        self.vol = grid.volume
        self.interior = np.zeros(shp, bool)
        self.interior[self.i0:self.i1, 1:-1, 1:-1] = True
        self.pressure = PressureSolver(grid, exchange, self.cfg.pressure)
        self._liquid_fraction_set = self.liquid_fraction.copy()
        self._liquid_fraction_version = 0
        self._diff_cache = None
        self._precs: dict = {}
        # what each stored diffusion preconditioner was factorized from, so that a
        # restart can refactorize the same one: name -> (mu_f, volume, drag, theta, dt)
        self._prec_inputs: dict[str, tuple] = {}
        self._prec_dt = None
        self._nstep = 0
        self.wall_tau: list[np.ndarray] = []
        self.wall_drag: np.ndarray | None = None
        # the arrays of the last step that its momentum balance is made of (references,
        # not copies: each step makes new ones), for :meth:`axial_momentum_terms`
        self._last_step: dict[str, Any] | None = None

    # -- helpers --------------------------------------------------------------------------
    def fill(self, *arrays: np.ndarray) -> None:
        """Refill the axial halos of the given arrays."""
        for a in arrays:
            self.ex.fill(a)

    def set_velocity(self, u: np.ndarray) -> None:
        """Set the velocity (3, NI, nj, nk); walls are forced to zero, halos filled."""
        self.u[:] = u
        self._zero_walls(self.u)
        self.fill(self.u)
        self._uc_prev = None

    def set_liquid_fraction(self, liquid_fraction: np.ndarray) -> None:
        """Set Phi (NI, nj, nk) at the current time (no continuity source this step)."""
        self.liquid_fraction[:] = liquid_fraction
        self.fill(self.liquid_fraction)
        self.pressure.set_liquid_fraction(self.liquid_fraction)
        self._liquid_fraction_set = self.liquid_fraction.copy()
        self._liquid_fraction_version += 1

    def momentum_budget(self) -> tuple[float, float]:
        """Axial momentum budget of the owned block [m^4/s^2]: (drive, loss).

        drive = F_x sum(Phi V) over the momentum-carrying nodes (wall half cells lumped
        onto P under wall functions); loss = the wall friction: the wall drag under wall
        functions, else minus the sum of the integrated viscous fluxes (interior faces
        cancel, so only the faces to the wall nodes remain). Equal at steady state.
        """
        i0, i1 = self.i0, self.i1
        liquid_volume = self.liquid_fraction * self.vol
        inner = self.interior
        fx = float(self.drive(self.t)[0])
        if self.turbulent and self.wall_drag is not None:
            vol = self.walls.lumped_volume(liquid_volume)
            drive = fx * float(vol[inner].sum())
            loss = float((self.wall_drag * self.u[0])[inner].sum())
        else:
            mu_f = np.zeros((3,) + self.g.shape)
            face_average(self.liquid_fraction * self.cfg.nu, i0, i1, mu_f)
            out = np.zeros(self.g.shape)
            from .viscous import scalar_diffusion

            scalar_diffusion(np.ascontiguousarray(self.u[0]), self.cg, mu_f, i0, i1, out)
            drive = fx * float(liquid_volume[inner].sum())
            loss = -float(out[inner].sum())
        return float(self.ex.sum(drive)), float(self.ex.sum(loss))

    def axial_momentum(self, nodes: np.ndarray | None = None) -> float:
        """The liquid's axial momentum ρ Σ Φ V u_x of this block's owned nodes, kg m/s.

        Φ V with the wall half cells lumped onto their P nodes under wall functions (the
        volume the step's momentum equation carries); wall nodes have u = 0. ``nodes``: an
        optional (NI, nj, nk) bool mask of the nodes to sum over. A local sum (not reduced
        over the blocks).
        """
        liquid_volume = self.liquid_fraction * self.vol
        if self.walls is not None:
            liquid_volume = self.walls.lumped_volume(liquid_volume)
        return self.cfg.rho * float((liquid_volume * self.u[0])[self._summed(nodes)].sum())

    def _summed(self, nodes: np.ndarray | None) -> np.ndarray:
        """The owned interior nodes (NI, nj, nk), within ``nodes`` if given."""
        return self.interior if nodes is None else self.interior & nodes

    def axial_momentum_terms(self, nodes: np.ndarray | None = None) -> dict[str, float] | None:
        """The axial momentum balance of the last step t^n → t^{n+1}, term by term, N.

        Over this block's owned interior nodes (or those of the (NI, nj, nk) bool mask
        ``nodes``), with m = ρ Φ^{n+1} V the nodes' liquid mass (wall half cells lumped onto
        P under wall functions), the step's momentum equation summed:

        ``momentum_rate`` = Σ m (u^{n+1} − u^n) / Δt equals, to the diffusion solver's
        tolerance, the sum of

        - ``drive``: Σ m F_x(t^{n+½}), the body force;
        - ``wall``: the pipe wall's friction: −ρ Σ c_d u** under wall functions (c_d the
          implicit wall drag of :class:`~.wall_functions.WallFunctions`, u** the
          velocity after diffusion), else the viscous flux through the faces to the wall
          nodes, ρ Σ (θ L_w u** + (1 − θ) L_w u*);
        - ``particles``: Σ V R_x − ρ Σ c_p u**, the momentum the particles gave this step
          (c_p their implicit drag, V K / ρ, under ``coupling.implicit_drag``);
        - ``pressure``: −Σ m ∂φ/∂x, the projection's pressure force (p = ρ φ);
        - ``transpose``: ρ Σ T_x, the explicit transpose-gradient stress;
        - ``advection``: Σ m (u* − u^n) / Δt, what the semi-Lagrangian advection, which
          is not conservative, adds or loses;
        - ``viscous``: ρ Σ (θ L u** + (1 − θ) L u*) less the wall part: zero over the whole
          domain (the interior faces cancel), over a sub-region the viscous flux through
          its boundary.

        ``momentum_change_rate`` is (M^{n+1} − M^n) / Δt of :meth:`axial_momentum`, which
        adds Σ ρ (Φ^{n+1} − Φ^n) V u^n / Δt (the liquid the particles displaced) to
        ``momentum_rate``. Local sums (not reduced over the blocks); None before the first
        step and after a restore.
        """
        last = self._last_step
        if last is None:
            return None
        from .viscous import scalar_diffusion

        rho, dt = self.cfg.rho, last["dt"]
        i0, i1 = self.i0, self.i1
        inside = self._summed(nodes)
        mvol = last["momentum_volume"]
        u_old, u_adv = last["u_old"][0], last["u_advected"][0]
        u_diff, u_new = last["u_diffused"][0], last["u_new"][0]
        theta = self.cfg.theta

        def laplacian(mu_f):
            out = np.zeros(self.g.shape)
            both = np.zeros(self.g.shape)
            for f, w in ((u_diff, theta), (u_adv, 1.0 - theta)):
                if w:
                    scalar_diffusion(np.ascontiguousarray(f), self.cg, mu_f, i0, i1, out)
                    both += w * out
            return rho * both

        mu_f = last["mu_f"]
        # the faces between a node and a wall node: the wall's viscous share
        mu_wall = np.zeros_like(mu_f)
        for m, n in ((1, mu_f.shape[2]), (2, mu_f.shape[3])):
            for face in (0, n - 2):
                idx = (m, slice(None)) + ((face, slice(None)) if m == 1 else
                                          (slice(None), face))
                mu_wall[idx] = mu_f[idx]
        lap_all, lap_wall = laplacian(mu_f), laplacian(mu_wall)
        wall = lap_wall
        if last["drag"] is not None:
            wall = wall - rho * last["drag"] * u_diff
        volume_old = last["liquid_fraction_old"] * self.vol
        if self.walls is not None:
            volume_old = self.walls.lumped_volume(volume_old)
        terms = {
            "drive": rho * float(last["force"][0]) * mvol,
            "wall": wall,
            "particles": self.vol * last["source"][0] - (
                0.0 if last["particle_drag"] is None
                else rho * last["particle_drag"] * u_diff),
            "pressure": -rho * mvol * last["grad_phi"][0],
            "transpose": rho * last["transpose"][0],
            "advection": rho * mvol * (u_adv - u_old) / dt,
            "viscous": lap_all - lap_wall,
            "momentum_rate": rho * mvol * (u_new - u_old) / dt,
            "momentum_change_rate": rho * (mvol * u_new - volume_old * u_old) / dt,
        }
        return {name: float(np.asarray(terms[name])[inside].sum()) for name in MOMENTUM_TERMS}

    @staticmethod
    def _zero_walls(u: np.ndarray) -> None:
        u[..., 0, :] = 0.0
        u[..., -1, :] = 0.0
        u[..., :, 0] = 0.0
        u[..., :, -1] = 0.0

    def stable_dt(self) -> float:
        """CFL-limited step [s] from the current velocity (global over blocks)."""
        uc = np.empty_like(self.u)
        contravariant(self.u, self.g.xi_x, uc)
        own = uc[:, self.i0:self.i1]
        umax = self.ex.max(float(np.abs(own).max()))
        uax = self.ex.max(float(np.abs(own[0]).max()))
        dt = self.cfg.dt_max
        if umax > 0:
            dt = min(dt, self.cfg.cfl / umax)
        if uax > 0:
            dt = min(dt, (self.g.halo - 1.5) / uax)
        return dt

    def _nu_eff(self) -> np.ndarray:
        if not self.turbulent:
            return np.full(self.g.shape, self.cfg.nu)
        c = self.cfg.kepsilon
        eddy_viscosity(self.k, self.eps, c.c_mu, c.nut_max_ratio * self.cfg.nu, self.nut)
        return self.cfg.nu + self.nut

    # -- the step -------------------------------------------------------------------------
    def step(self, dt: float | None = None, liquid_fraction_new: np.ndarray | None = None
             ) -> StepInfo:
        """Advance one step; ``liquid_fraction_new`` is Phi at t^{n+1} (halo filled)."""
        g, cfg = self.g, self.cfg
        i0, i1 = self.i0, self.i1
        if dt is None:
            dt = self.stable_dt()
        liquid_fraction_old = self.liquid_fraction.copy()
        u_old = self.u
        if liquid_fraction_new is not None:
            if self._changed_anywhere(liquid_fraction_new, self.liquid_fraction):
                self._liquid_fraction_version += 1
            self.liquid_fraction[:] = liquid_fraction_new
            self.fill(self.liquid_fraction)
        liquid_fraction = self.liquid_fraction
        nu_eff = self._nu_eff()

        # 1. semi-Lagrangian advection
        uc = np.empty_like(self.u)
        contravariant(self.u, g.xi_x, uc)
        um = uc if self._uc_prev is None else 1.5 * uc - 0.5 * self._uc_prev
        self._uc_prev = uc
        pts = np.zeros_like(self.u)
        dmax = departure_points(np.ascontiguousarray(um), dt, i0, i1,
                                cfg.trajectory_iterations, pts)
        if dmax > g.halo - 1.0:
            raise RuntimeError(f"axial departure {dmax:.2f} cells exceeds the halo "
                               f"({g.halo}); reduce dt")
        ustar = advect(self.u, pts, i0, i1, cfg.bounded_velocity)
        self._zero_walls(ustar)
        self.fill(ustar)
        u_advected = ustar
        if self.turbulent:
            kstar, estar = advect(np.stack((self.k, self.eps)), pts, i0, i1, True)
            self.fill(kstar, estar)

        # 2. diffusion (theta scheme on the Laplacian part) + body forces
        liquid_fraction_face = np.zeros((3,) + g.shape)
        face_average(liquid_fraction, i0, i1, liquid_fraction_face)
        mu_f = np.zeros((3,) + g.shape)
        face_average(liquid_fraction * nu_eff, i0, i1, mu_f)
        if self.turbulent:
            drag, prod_w, eps_w, self.wall_tau = self.walls.apply(ustar, kstar, mu_f,
                                                                  liquid_fraction_face)
            self.wall_drag = drag
        else:
            drag = None
        liquid_volume = liquid_fraction * self.vol
        mvol = liquid_volume if drag is None else self.walls.lumped_volume(liquid_volume)
        # the particles' drag −K u^{n+1} is implicit beside the wall's (m^3/s per node)
        particle_drag = (None if self.particle_drag is None
                         else self.vol * self.particle_drag / cfg.rho)
        implicit_drag = drag if particle_drag is None else (
            particle_drag if drag is None else drag + particle_drag)
        diff = self._momentum_diffusion(mu_f, mvol, dt, implicit_drag)
        du = np.zeros((3, 3) + g.shape)
        velocity_gradients(ustar, i0 - 1, i1 + 1, du)
        trans = np.zeros_like(self.u)
        if self.turbulent or self._liquid_fraction_version > 0 or np.ptp(liquid_fraction) > 0:
            gmu = np.zeros_like(self.u)
            node_gradient(np.ascontiguousarray(liquid_fraction * nu_eff), g.xi_x, i0, i1, gmu)
            transpose_stress(du, g.xi_x, gmu, self.vol, i0, i1, trans)
        force = self.drive(self.t + 0.5 * dt)
        unew = ustar.copy()
        # explicit: the transpose-gradient part of the stress, body force, source R; the
        # three components are solved together (one set of collectives)
        src = trans + mvol[None] * force[:, None, None, None] + self.vol * self.source / cfg.rho
        unew[:, i0:i1] = diff.solve(ustar, src)
        # a stale reused preconditioner may have been replaced in the solve: keep that one
        self._keep_precond("u", diff, (mu_f, mvol, implicit_drag, self.cfg.theta, dt))
        self._zero_walls(unew)
        self.fill(unew)
        ustar = unew

        # 3. projection
        if self._changed_anywhere(liquid_fraction, self._liquid_fraction_set):
            self.pressure.set_liquid_fraction(liquid_fraction)
            self._liquid_fraction_set = liquid_fraction.copy()
        fstar = np.zeros_like(self.u)
        face_flux(ustar, g.s_x, liquid_fraction, g.wj, g.wk, i0, i1, fstar)
        match_interface_flux(self.ex, fstar, i0, i1, self.pressure.interface_share)
        div = np.zeros(g.shape)
        divergence(fstar, i0, i1, div)
        volume_rate = (liquid_fraction - liquid_fraction_old) * self.vol / dt
        b = (div + volume_rate)[i0:i1].ravel() / dt
        sol, info = self.pressure.solve(b)
        pphi = np.zeros(g.shape)
        pphi[i0:i1] = sol.reshape((g.ni,) + g.shape[1:])
        self.fill(pphi)
        self.flux = fstar - dt * self.pressure.face_gradient(pphi)
        divergence(self.flux, i0, i1, div)
        cont = self._continuity_residual(div + volume_rate, volume_rate)
        grad = np.zeros_like(self.u)
        node_gradient(pphi, g.xi_x, i0, i1, grad)
        unew = ustar - dt * grad
        self._zero_walls(unew)
        self.fill(unew)
        self.u = unew
        self.p = cfg.rho * pphi

        # 4. k-epsilon
        if self.turbulent:
            self._turbulence(kstar, estar, nu_eff, liquid_fraction_face, liquid_volume, dt,
                             prod_w, eps_w, du)

        self._last_step = {"dt": dt, "u_old": u_old, "u_advected": u_advected,
                           "u_diffused": ustar, "u_new": self.u, "momentum_volume": mvol,
                           "liquid_fraction_old": liquid_fraction_old, "drag": drag,
                           "mu_f": mu_f, "force": force, "source": self.source,
                           "particle_drag": particle_drag,
                           "transpose": trans, "grad_phi": grad}
        self.t += dt
        self._prec_dt = dt
        self._nstep += 1
        return StepInfo(self.t, dt, info.iterations, info.residual, cont,
                        diff.iterations)

    def _changed_anywhere(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True on every rank if ``a`` differs from ``b`` on any rank.

        What follows a change (the pressure solver's refresh decision, rebuilding the
        diffusion operator) has collectives, so all ranks must agree, also when Phi
        changes only in some blocks (particles in part of the pipe).
        """
        return self.ex.max(float(not np.array_equal(a, b))) > 0.0

    def _continuity_residual(self, net: np.ndarray, volume_rate: np.ndarray) -> float:
        """max |D F + V dPhi/dt| over max of the gross flux through a dual cell.

        The gross flux (sum of |F| over the cell's faces plus |V dPhi/dt|) is the scale
        the net imbalance is compared with, so the measure is a relative one even when the
        net divergence before projection is itself small.
        """
        i0, i1 = self.i0, self.i1
        a = np.abs(self.flux)
        gross = a.sum(axis=0) + np.abs(volume_rate)
        gross[1:] += a[0, :-1]
        gross[:, 1:] += a[1, :, :-1]
        gross[:, :, 1:] += a[2, :, :, :-1]
        num = self.ex.max(float(np.abs(net[i0:i1]).max()))
        den = self.ex.max(float(gross[i0:i1].max()))
        return num / den if den > 0 else num

    def _momentum_diffusion(self, mu_f: np.ndarray, liquid_volume: np.ndarray,
                            dt: float, drag: np.ndarray | None) -> ImplicitDiffusion:
        """The momentum diffusion solver; reused while dt, Phi and nu_eff are unchanged."""
        key = (dt, self._liquid_fraction_version)
        if (not self.turbulent and self.particle_drag is None
                and self._diff_cache is not None and self._diff_cache[0] == key):
            return self._diff_cache[1]
        diff = ImplicitDiffusion(self.g, self.ex, self.cg, mu_f, liquid_volume, self.cfg.theta, dt,
                                 drag=drag, precond=self._reuse_precond("u", dt),
                                 jacobi_below=self.cfg.diffusion_jacobi_below)
        self._keep_precond("u", diff, (mu_f, liquid_volume, drag, self.cfg.theta, dt))
        self._diff_cache = (key, diff)
        return diff

    def _reuse_precond(self, name: str, dt: float):
        """A stored diffusion preconditioner if it is young enough and dt is unchanged."""
        every = self.cfg.diffusion_refactor_every
        if (every <= 0 or name not in self._precs
                or self._prec_dt != dt or self._nstep % every == 0):
            return None
        return self._precs[name]

    def _keep_precond(self, name: str, solver: ImplicitDiffusion, inputs: tuple) -> None:
        """Store a diffusion solver's preconditioner (and, if new, what built it)."""
        if solver.op.precond is not self._precs.get(name):
            self._prec_inputs[name] = inputs
        self._precs[name] = solver.op.precond

    # -- restart --------------------------------------------------------------------------
    _STATE_ARRAYS = ("u", "p", "liquid_fraction", "source", "k", "eps", "nut", "flux",
                     "_liquid_fraction_set")
    _STATE_SCALARS = ("t", "_liquid_fraction_version", "_nstep", "_prec_dt")

    def state(self) -> dict[str, Any]:
        """Everything the next steps depend on, for a bit-for-bit restart on this rank.

        Fields with their halos (their shapes as above), the previous step's
        contravariant velocity (the advection's extrapolation), the step counters, the
        wall drag, and the inputs of the stored preconditioners: the pressure solver's
        ``factorization_state`` (the liquid fraction its preconditioner was factorized at
        and its refresh policy's counters) and, per diffusion solve, the face
        viscosities, volumes and dt it was built from. Arrays are copies; the layout is
        this rank's block, so :meth:`restore` needs the same decomposition.
        """
        out: dict[str, Any] = {name: getattr(self, name).copy() for name in self._STATE_ARRAYS}
        out.update({name: getattr(self, name) for name in self._STATE_SCALARS})
        out["uc_prev"] = None if self._uc_prev is None else self._uc_prev.copy()
        out["wall_drag"] = None if self.wall_drag is None else self.wall_drag.copy()
        out["pressure"] = self.pressure.factorization_state()
        out["diffusion_preconditioners"] = {
            name: tuple(None if a is None else np.copy(a) for a in inputs)
            for name, inputs in self._prec_inputs.items()}
        return out

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state` of a solver on the same grid block and config."""
        missing = [k for k in (*self._STATE_ARRAYS, *self._STATE_SCALARS, "uc_prev",
                               "wall_drag", "pressure", "diffusion_preconditioners")
                   if k not in state]
        if missing:
            raise ValueError(f"fluid state lacks {missing}")
        for name in self._STATE_ARRAYS:
            a = np.asarray(state[name], dtype=float)
            if a.shape != getattr(self, name).shape:
                raise ValueError(f"fluid state: {name} has shape {a.shape}, this block "
                                 f"{getattr(self, name).shape}")
            setattr(self, name, a.copy())
        for name in self._STATE_SCALARS:
            setattr(self, name, state[name])
        self._uc_prev = None if state["uc_prev"] is None else np.array(state["uc_prev"])
        self.wall_drag = None if state["wall_drag"] is None else np.array(state["wall_drag"])
        self.pressure.restore(self._liquid_fraction_set, state["pressure"])
        self._diff_cache = None
        self._last_step = None
        self._precs, self._prec_inputs = {}, {}
        for name, inputs in state["diffusion_preconditioners"].items():
            mu_f, vol, drag, theta, dt = inputs
            rebuilt = ImplicitDiffusion(self.g, self.ex, self.cg, mu_f, vol, theta, dt,
                                        drag=drag,
                                        jacobi_below=self.cfg.diffusion_jacobi_below)
            self._precs[name] = rebuilt.op.precond
            self._prec_inputs[name] = inputs

    def _turbulence(self, kstar, estar, nu_eff, liquid_fraction_face, liquid_volume, dt,
                    prod_w, eps_w, du):
        g, c = self.g, self.cfg.kepsilon
        i0, i1 = self.i0, self.i1
        nu = self.cfg.nu
        k_old, e_old = self.k, self.eps
        mu_k = np.zeros((3,) + g.shape)
        mu_e = np.zeros((3,) + g.shape)
        face_average(self.liquid_fraction * (nu + self.nut / c.sigma_k), i0, i1, mu_k)
        face_average(self.liquid_fraction * (nu + self.nut / c.sigma_e), i0, i1, mu_e)
        self.walls.k_wall_faces(mu_k)
        self.walls.k_wall_faces(mu_e)
        fields = []
        # k at P stands for the wall layer as P's momentum does (wall half cell lumped)
        kvol = self.walls.lumped_volume(liquid_volume)
        for f, mu, vol in ((kstar, mu_k, kvol), (estar, mu_e, liquid_volume)):
            name = "k" if f is kstar else "eps"
            solver = ImplicitDiffusion(g, self.ex, self.cg, mu, vol, self.cfg.theta_turb, dt,
                                       precond=self._reuse_precond(name, dt),
                                       jacobi_below=self.cfg.diffusion_jacobi_below)
            self._keep_precond(name, solver, (mu, vol, None, self.cfg.theta_turb, dt))
            v = f.copy()
            v[i0:i1] = solver.solve(f)
            self._keep_precond(name, solver, (mu, vol, None, self.cfg.theta_turb, dt))
            fields.append(v)
        knew, enew = fields
        # production from the projected velocity
        velocity_gradients(self.u, i0, i1, du)
        s2 = np.zeros(g.shape)
        strain_rate_sq(du, g.xi_x, i0, i1, s2)
        prod = self.nut * s2
        isp = self.walls.is_p
        prod[isp] = prod_w[isp]
        knew = np.maximum(knew, c.k_min)
        enew = np.maximum(enew, c.eps_min)
        if self.turbulence_damping is None:
            source_update(knew, enew, k_old, e_old, prod, dt, c.c1, c.c2, c.k_min, c.eps_min)
        else:
            speed = np.sqrt(np.einsum("i...,i...->...", self.u, self.u))
            source_update_damped(knew, enew, k_old, e_old, prod, dt, c.c1, c.c2, c.k_min,
                                 c.eps_min, self.turbulence_damping(self.liquid_fraction,
                                                                    speed))
        if self.turbulence_length_limit is not None:
            limit_length_scale(knew, enew, self.turbulence_length_limit(self.liquid_fraction),
                               c.c_mu)
        enew[isp] = np.maximum(c.c_mu**0.75 * knew[isp]**1.5
                               / (c.kappa * self.walls.ymin[isp]), c.eps_min)
        del eps_w, nu_eff, liquid_fraction_face
        # wall nodes: copy the first interior values (not solved; used only in averages)
        for arr in (knew, enew):
            arr[:, 0, :] = arr[:, 1, :]
            arr[:, -1, :] = arr[:, -2, :]
            arr[:, :, 0] = arr[:, :, 1]
            arr[:, :, -1] = arr[:, :, -2]
        self.fill(knew, enew)
        self.k, self.eps = knew, enew
