"""Validation cases of the fluid–particle coupling (registered with solver.validation).

Every case runs the coupled model (``solver.cases.setup.coupled_model``) in the reference
pipe (D = 50 mm, periodic over 90 mm) on a coarse grid, laminar water, and compares with
a drag law, an ODE or an exact budget. Tolerances are the coupling issue's acceptance
limits; docs/validation.md gives the reasons and the measured figures.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from solver import reference
from solver.coupling.forces import ADDED_MASS, drag_factor
from solver.validation.registry import Measurement, validation_case

RHO_F = reference.WATER_DENSITY
NU = reference.WATER_VISCOSITY
MU = RHO_F * NU
G = reference.GRAVITY

#: (diameter m, density kg/m³) of the settling checks: particle Reynolds numbers at the
#: Schiller–Naumann terminal velocity of about 1, 50 and 300.
SETTLING_POINTS = ((1.8e-4, 1400.0), (1e-3, 1300.0), (2e-3, 1550.0))


def pipe(n_cross: int = 16, n_axial: int = 24):
    """The reference pipe's grid at a coarse resolution (1 mm first cell)."""
    from solver.grid.pipe import make_pipe

    return make_pipe(diameter=reference.PIPE_DIAMETER, length=reference.PIPE_LENGTH,
                     n_axial=n_axial, n_cross=n_cross, first_cell=1e-3)


def terminal_velocity(d: float, rho_p: float) -> float:
    """Schiller–Naumann terminal speed (m/s) of a sphere in unbounded still water."""
    dm_g = (rho_p - RHO_F) * G * math.pi / 6.0 * d**3
    return brentq(lambda v: dm_g - drag_factor(1.0, d, RHO_F, MU, v) * v, 1e-12, 10.0)


def settling_ode(d: float, rho_p: float, added_mass: bool, t: np.ndarray) -> np.ndarray:
    """v(t) (m/s) of (m + m_a) dv/dt = (ρp − ρf) V g − K(v) v from rest, to 1e-10."""
    vp = math.pi / 6.0 * d**3
    m_eff = rho_p * vp + (ADDED_MASS * RHO_F * vp if added_mass else 0.0)
    dm_g = (rho_p - RHO_F) * G * vp

    def rhs(_t, v):
        return [(dm_g - drag_factor(1.0, d, RHO_F, MU, abs(v[0])) * v[0]) / m_eff]

    sol = solve_ivp(rhs, (0.0, float(t[-1])), [0.0], t_eval=t, rtol=1e-10, atol=1e-14,
                    method="LSODA")
    return sol.y[0]


def one_sphere(grid, d: float, rho_p: float, *, two_way: bool, added_mass: bool = True,
               dt_f: float, substeps: int, comm=None):
    """A sphere at the pipe axis, gravity along −x (the periodic axis, so it falls freely)."""
    from solver.cases.setup import coupled_model
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.fluid.solver import FluidConfig

    model = coupled_model(
        grid, [Species(d, rho_p)], ContactModel(), fluid_config=FluidConfig(),
        gravity=(-G, 0.0, 0.0), dem_dt=dt_f / substeps, comm=comm,
        coupling=CouplingConfig(substeps=substeps, force_updates=substeps, two_way=two_way,
                                added_mass=added_mass))
    model.particles.add_particles(np.array([[0.06, 0.0013, -0.0011]]), np.array([0]))
    return model


def settling_run(grid, d: float, rho_p: float, *, two_way: bool, added_mass: bool = True,
                 relax_times: float = 6.0, steps_per_relax: int = 20, substeps: int = 10):
    """(t, v) of the sphere's fall speed after each liquid step, and the SN v_t.

    The liquid step is 1/``steps_per_relax`` of the relaxation time v_t / g' (g' the
    initial acceleration), with ``substeps`` force updates each; the run lasts
    ``relax_times`` relaxation times.
    """
    v_t = terminal_velocity(d, rho_p)
    vp = math.pi / 6.0 * d**3
    g_eff = (rho_p - RHO_F) * G * vp / ((rho_p + ADDED_MASS * RHO_F) * vp)
    t_relax = v_t / g_eff
    dt_f = t_relax / steps_per_relax
    model = one_sphere(grid, d, rho_p, two_way=two_way, added_mass=added_mass, dt_f=dt_f,
                       substeps=substeps)
    n = int(round(relax_times * steps_per_relax))
    t, v = np.zeros(n + 1), np.zeros(n + 1)
    for s in range(n):
        model.advance(1)
        t[s + 1] = model.time
        v[s + 1] = -model.particles.p.vel_c[0, 0]
    return t, v, v_t, model


@validation_case("settling", reduced={"points": 2}, diameter=tuple(p[0] for p in SETTLING_POINTS),
                 density=tuple(p[1] for p in SETTLING_POINTS), points=3, n_cross=16,
                 n_axial=24)
def settling(diameter: tuple, density: tuple, points: int, n_cross: int, n_axial: int
             ) -> list[Measurement]:
    """A sphere reaching terminal velocity in still water, against Schiller–Naumann.

    Per (diameter, density) pair (the first ``points`` of them): with the liquid not
    feeling the particle (one-way; the liquid stays at rest), the terminal speed within
    1% of the Schiller–Naumann value and the transient v(t) within 1% of v_t of the ODE
    with the effective mass m + C_A ρf V_p (and, to show the check can tell, further
    than that from the ODE without added mass); two-way, the terminal speed within 5%
    (the particle's own wake, smoothed over the kernel, moves the liquid it sees).
    """
    if len(diameter) != len(density):
        raise ValueError("diameter and density need the same number of entries")
    grid = pipe(n_cross, n_axial)
    out = []
    for d, rho_p in list(zip(diameter, density, strict=True))[:points]:
        t, v, v_t, _ = settling_run(grid, d, rho_p, two_way=False)
        re = v_t * d / NU
        par = {"diameter": d, "density": rho_p, "re": re}
        out.append(Measurement("terminal_velocity_one_way", v[-1], v_t, 0.01, par))
        ode = settling_ode(d, rho_p, True, t)
        ode_plain = settling_ode(d, rho_p, False, t)
        out.append(Measurement("transient_error_added_mass", float(np.abs(v - ode).max() / v_t),
                               0.0, 0.01, par, absolute=True))
        out.append(Measurement("transient_gap_without_added_mass",
                               float(np.abs(v - ode_plain).max() / v_t), 0.0, 0.01, par,
                               passed_override=bool(np.abs(v - ode_plain).max() / v_t > 0.01)))
        t2, v2, _, _ = settling_run(grid, d, rho_p, two_way=True)
        out.append(Measurement("terminal_velocity_two_way", v2[-1], v_t, 0.05, par))
    return out


@validation_case("tracer", reduced={"periods": 1.5}, periods=2.0, u0=0.15,
                 period=0.18,
                 steps_per_period=180)
def tracer(periods: float, u0: float, period: float, steps_per_period: int
           ) -> list[Measurement]:
    """A neutrally buoyant sphere follows the pipe's oscillating core flow.

    Drive F = U0 ω cos ωt from rest: outside the Stokes layer (√(2ν/ω) = 0.24 mm at
    T = 0.18 s) the liquid moves as a plug, u = U0 sin ωt. A sphere with ρp = ρf at the
    axis feels the drive's pressure gradient ρf V_p F, the added mass and the drag, and
    must move with the liquid: amplitude within 1% of U0 and phase within 1% of a period,
    fitted over the last period.
    """
    from solver.cases.setup import coupled_model
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.fluid.solver import FluidConfig, oscillating_drive

    dt_f = period / steps_per_period
    substeps = 10
    model = coupled_model(pipe(), [Species(2e-3, RHO_F)], ContactModel(),
                          fluid_config=FluidConfig(), drive=oscillating_drive(u0, period),
                          dem_dt=dt_f / substeps,
                          coupling=CouplingConfig(substeps=substeps, force_updates=substeps))
    model.particles.add_particles(np.array([[0.045, 0.0013, -0.0011]]), np.array([0]))
    n = int(round(periods * steps_per_period))
    t, v = np.zeros(n), np.zeros(n)
    for s in range(n):
        model.advance(1)
        t[s], v[s] = model.time, model.particles.p.vel_c[0, 0]
    last = t > t[-1] - period
    omega = 2 * np.pi / period
    basis = np.column_stack([np.sin(omega * t[last]), np.cos(omega * t[last])])
    (a, b), *_ = np.linalg.lstsq(basis, v[last], rcond=None)
    par = {"u0": u0, "period": period, "dt_f": dt_f}
    return [Measurement("amplitude", float(np.hypot(a, b)), u0, 0.01, par),
            Measurement("phase_lag_periods", float(np.arctan2(b, a) / (2 * np.pi)), 0.0,
                        0.01, par, absolute=True)]


@validation_case("coupled-momentum", reduced={"steps": 200}, steps=1000, particles=40)
def coupled_momentum(steps: int, particles: int) -> list[Measurement]:
    """What the particles lose to the liquid, the liquid gets: momentum exchange exact.

    Gravity off and the pressure-gradient force off, a cloud of grains near the axis
    moving through still water and colliding. Every impulse of drag, lift and added mass
    (implicit, through the effective mass) goes back as R, one liquid step later, so
    particle momentum + impulse handed to the liquid + impulse in flight is constant to
    1e-10 of the initial momentum over ``steps`` coupled steps. (The liquid's own
    momentum is not conserved exactly: semi-Lagrangian advection is not conservative and
    the walls take their share; its change is reported, not checked.)
    """
    from solver.cases.setup import coupled_model
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.dem.insertion import box_bed
    from solver.fluid.solver import FluidConfig

    species = [Species(2e-3, 2000.0), Species(3e-3, 2000.0)]
    model = coupled_model(pipe(), species, ContactModel(restitution=0.5),
                          fluid_config=FluidConfig(), gravity=(0.0, 0.0, 0.0),
                          coupling=CouplingConfig(substeps=20, force_updates=4,
                                                  pressure_gradient=False))
    rng = np.random.default_rng(7)
    pos, kinds = box_bed(species, [particles - particles // 3, particles // 3],
                         reference.PIPE_LENGTH, 0.016, 0.016, rng)
    pos[:, 1:] -= 0.008     # a cloud around the axis
    vel = rng.normal(0.0, 0.02, (particles, 3))
    vel[:, 0] += 0.1
    dem = model.particles
    dem.add_particles(pos, kinds, vel=vel)
    mass = np.array([s.mass for s in species])

    def particle_momentum():
        n = dem.p.n_own
        return dem.topo.sum((mass[dem.p.species[:n], None] * dem.p.vel[:n]).sum(axis=0))

    liquid = model.liquid

    def liquid_momentum():
        g = liquid.g
        own = (liquid.liquid_fraction * g.volume)[g.owned]
        return liquid.ex.sum((liquid.u[:, g.owned] * own).sum(axis=(1, 2, 3))) * liquid.cfg.rho

    p0, l0 = particle_momentum(), liquid_momentum()
    model.advance(steps)
    c = model.coupling
    total = particle_momentum() + c.impulse_to_liquid + c.pending_impulse()
    scale = float(np.linalg.norm(p0))
    par = {"steps": steps, "particles": particles,
           "particle_momentum_change": (particle_momentum() - p0).tolist(),
           "liquid_momentum_change": (liquid_momentum() - l0).tolist(),
           "impulse_to_liquid": c.impulse_to_liquid.tolist()}
    return [Measurement("exchange_imbalance", float(np.linalg.norm(total - p0) / scale), 0.0,
                        1e-10, par, absolute=True)]
