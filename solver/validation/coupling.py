"""Validation cases of the fluid–particle coupling (registered with solver.validation).

Every case runs the coupled model (``solver.model.Model.coupled``) in the reference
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
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.fluid.solver import FluidConfig
    from solver.model import Model

    model = Model.coupled(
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
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.fluid.solver import FluidConfig, oscillating_drive
    from solver.model import Model

    dt_f = period / steps_per_period
    substeps = 10
    model = Model.coupled(pipe(), [Species(2e-3, RHO_F)], ContactModel(),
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
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.dem.insertion import box_bed
    from solver.fluid.solver import FluidConfig
    from solver.model import Model

    species = [Species(2e-3, 2000.0), Species(3e-3, 2000.0)]
    model = Model.coupled(pipe(), species, ContactModel(restitution=0.5),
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


# -- decomposition ------------------------------------------------------------------------
#: The bed of the decomposition and restart checks: (S, L) counts of the reference mix.
CHECK_BED = (60, 30)


def _exchange(grid, comm, halo: int = 3):
    from solver.parallel.decomposition import Decomposition

    return Decomposition(comm).axial_exchange(grid.n_axial, halo)[0]


def bed_model(comm=None, steps_between_updates: int = 10, *, layout: str = "colocated",
              time_coupling: str = "sequential", dispersion: bool = False,
              implicit_drag: bool = False):
    """The coupled check bed: 60 S + 30 L grains dropped into a pipe under the drive.

    A random, seeded, non-overlapping mix in the lower half of the coarse pipe, released
    at rest into water at rest under the reference drive (U0 = 0.15 m/s, T = 0.18 s);
    laminar liquid, 50 DEM steps per liquid step in 5 force updates. Deterministic for a
    rank count; ``comm`` None or of size 1 is one rank. ``layout``: "colocated"
    or "concurrent" (``Model.coupled``'s layouts; concurrent: an even number of ranks,
    ``time_coupling`` "lagged"); ``time_coupling``: "sequential" or "lagged"
    (``CouplingConfig``). ``dispersion``: a k–ε liquid (k = 1.5 (0.1 U0)², ε from a
    mixing length of 3.5 mm) whose velocity fluctuation the grains see
    (``coupling.dispersion``). ``implicit_drag``: the liquid takes the drag locally and
    implicitly (``CouplingConfig.implicit_drag``). The grains are added on the ranks that
    hold particles.
    """
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.dem.insertion import pipe_bed
    from solver.fluid.solver import FluidConfig, oscillating_drive
    from solver.grid.walls import inscribed_radius
    from solver.model import Model

    if layout not in ("colocated", "concurrent"):
        raise ValueError(f"layout must be 'colocated' or 'concurrent', got {layout!r}")
    grid = pipe()
    species = [Species(g.diameter, g.density, g.name) for g in reference.MIX]
    pos, idx = pipe_bed(species, list(CHECK_BED), inscribed_radius(grid), grid.length,
                        np.random.default_rng(5))
    fluid = (FluidConfig(turbulence="k-epsilon", theta=1.0) if dispersion
             else FluidConfig())
    model = Model.coupled(grid, species, ContactModel(), fluid_config=fluid,
                          drive=oscillating_drive(0.15, 0.18), comm=comm, layout=layout,
                          coupling=CouplingConfig(substeps=50, force_updates=5,
                                                  time_coupling=time_coupling,
                                                  turbulent_dispersion=dispersion,
                                                  implicit_drag=implicit_drag,
                                                  dispersion_seed=3))
    if dispersion and model.liquid is not None:
        k0 = 1.5 * (0.1 * 0.15) ** 2
        model.liquid.k[:] = k0
        model.liquid.eps[:] = model.liquid.cfg.kepsilon.c_mu**0.75 * k0**1.5 / 3.5e-3
    if model.particles is not None:
        model.particles.add_particles(pos, idx)
    return model


def deposition_scatter(grid, comm=None) -> dict[str, np.ndarray] | None:
    """Deposit a fixed scatter of 400 particles on this rank layout (see the MPI module).

    Returns on rank 0 the gathered solid volume (n_axial, nj, nk) m³ and source
    (n_axial, nj, nk, 3) N, and the totals Σ V_p and Σ F of the scatter; None elsewhere.
    """
    from solver.coupling.deposition import Deposition
    from solver.coupling.layout import colocated_box
    from solver.fluid.geometry import from_periodic_grid
    from solver.grid.locate import locate
    from solver.parallel.slab import SlabTopology

    ex = _exchange(grid, comm)
    counts = [grid.n_axial] if ex.size == 1 else ex.counts
    box, bounds = colocated_box(grid, counts)
    rng = np.random.default_rng(11)
    n = 400
    r_max = 0.025 - 1.2e-3
    r = r_max * np.sqrt(rng.uniform(0.0, 1.0, n))
    r[: n // 4] = r_max                       # in the first cells at the wall
    th = rng.uniform(0.0, 2 * np.pi, n)
    x = rng.uniform(box.x0, box.x0 + box.length, n)
    # on and next to every slab face of the 2- and 4-rank layouts, and the seam
    faces = np.concatenate([colocated_box(grid, c)[1] for c in
                            ([grid.n_axial], *(_counts(grid, k) for k in (2, 4)))])
    x[: 3 * len(faces)] = np.concatenate([faces - 1e-4, faces, faces + 1e-4])
    pos = np.column_stack([x, r * np.cos(th), r * np.sin(th)])
    pos[:, 0] = box.x0 + np.mod(pos[:, 0] - box.x0, box.length)
    volume = rng.uniform(4e-9, 1.4e-8, n)
    force = rng.normal(size=(n, 3)) * 1e-4
    topo = SlabTopology(box.x0, box.length, True, comm if ex.size > 1 else None, bounds)
    mine = topo.slab_of(pos[:, 0]) == topo.rank
    block = from_periodic_grid(grid, ex.halo, ex.i_offset, ex.ni)
    dep = Deposition(grid, block, ex, 6e-3)
    cells, _, status = locate(grid.nodes, pos[mine], period=grid.length)
    if np.any(status != 0):
        raise RuntimeError("a scatter particle is outside the grid")
    solid, source = dep.deposit(pos[mine], volume[mine], force[mine], cells)
    solid_all = ex.gather(solid)
    source_all = ex.gather(np.ascontiguousarray(np.moveaxis(source, 0, -1)))
    if ex.rank != 0:
        return None
    return {"solid": solid_all, "source": source_all, "volume_total": np.array(volume.sum()),
            "force_total": force.sum(axis=0), "force_scale": np.array(np.abs(force).sum())}


def _counts(grid, ranks: int) -> list[int]:
    from solver.coupling.layout import liquid_counts

    return liquid_counts(grid, ranks)


def _mpi_npz(ranks: int, *args: str, timeout: float = 600.0,
             module: str = "solver.validation.mpi.coupling") -> dict[str, np.ndarray]:
    """Run the MPI check ``module`` (default ``solver.validation.mpi.coupling``) on
    ``ranks`` ranks; its saved arrays."""
    import tempfile
    from pathlib import Path

    from solver.parallel.launch import run_mpi

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.npz"
        run_mpi([module, args[0], str(out), *args[1:]], ranks, timeout=timeout)
        with np.load(out) as f:
            return {k: f[k] for k in f.files}


@validation_case("deposition", reduced={"ranks": (2, 4), "refine": False}, ranks=(2, 4),
                 refine=True)
def deposition(ranks: tuple[int, ...], refine: bool) -> list[Measurement]:
    """Σ C V = Σ V_p and Σ R V = Σ F to 1e-12 across walls, seam, ranks; grid independence.

    A fixed scatter of 400 particles, a quarter in the first cells at the wall and many on
    and next to the slab faces and the seam, deposited on 1 rank (in process) and on each
    of ``ranks`` ranks (MPI, co-located slabs): each layout's sums within 1e-12 of the
    particles' totals (relative), and its fields equal to the 1-rank fields within 1e-12
    of their largest value (only summation order differs). ``refine``: the two-way
    settling speed at Re ≈ 50 changes by less than 2% when the grid is refined from
    16 x 24 to 24 x 36 cells at the fixed 6 mm bandwidth.
    """
    grid = pipe()
    serial = deposition_scatter(grid)
    out = []

    def sums(res, label):
        vol_err = abs(res["solid"].sum() - res["volume_total"]) / res["volume_total"]
        f_err = (np.abs(res["source"].sum(axis=(0, 1, 2)) - res["force_total"]).max()
                 / res["force_scale"])
        return [Measurement("volume_sum", float(vol_err), 0.0, 1e-12, {"layout": label},
                            absolute=True),
                Measurement("force_sum", float(f_err), 0.0, 1e-12, {"layout": label},
                            absolute=True)]

    out += sums(serial, "1 rank")
    for r in ranks:
        res = _mpi_npz(r, "deposition")
        out += sums(res, f"{r} ranks")
        for name in ("solid", "source"):
            diff = np.abs(res[name] - serial[name]).max() / np.abs(serial[name]).max()
            out.append(Measurement(f"{name}_vs_1_rank", float(diff), 0.0, 1e-12,
                                   {"ranks": r}, absolute=True))
    if refine:
        d, rho_p = SETTLING_POINTS[1]
        speeds = []
        for n_cross, n_axial in ((16, 24), (24, 36)):
            _, v, _, _ = settling_run(pipe(n_cross, n_axial), d, rho_p, two_way=True)
            speeds.append(v[-1])
        out.append(Measurement("settling_refined", speeds[1], speeds[0], 0.02,
                               {"coarse": speeds[0], "fine": speeds[1], "diameter": d,
                                "density": rho_p}))
    return out


@validation_case("decomposition-coupled", reduced={"ranks": (2, 4)}, ranks=(2, 4),
                 steps=50)
def decomposition_coupled(ranks: tuple[int, ...], steps: int) -> list[Measurement]:
    """1, 2 and 4 ranks agree to 1e-8 after 50 coupled steps of the check bed.

    The check bed (:func:`bed_model`, 90 grains falling into the driven liquid) on one
    rank and on each of ``ranks`` (co-located slabs and liquid blocks; 4 ranks
    oversubscribe this machine). Measured after ``steps`` liquid steps (2,500 DEM steps):
    max over particles of |x_R − x_1| over the largest displacement, the same for the
    velocities over the largest speed, and max |u_R − u_1| / max |u_1| and the same for
    the pressure. Only the order of sums differs, so round-off level is expected; 1e-8
    is the issue's limit.
    """
    base = _mpi_npz(1, "run", "--steps", str(steps))
    out = []
    for r in ranks:
        res = _mpi_npz(r, "run", "--steps", str(steps))
        assert np.array_equal(res["particle_gid"], base["particle_gid"])
        scale_x = np.abs(base["particle_pos"] - base["particle_pos0"]).max()
        scale_v = np.abs(base["particle_vel"]).max()
        par = {"ranks": r, "steps": steps}
        out += [
            Measurement("positions", float(np.abs(res["particle_pos"] - base["particle_pos"]).max()
                                           / scale_x), 0.0, 1e-8, par, absolute=True),
            Measurement("velocities", float(np.abs(res["particle_vel"] - base["particle_vel"]).max()
                                            / scale_v), 0.0, 1e-8, par, absolute=True),
            Measurement("liquid_velocity", float(np.abs(res["liquid_u"] - base["liquid_u"]).max()
                                                 / np.abs(base["liquid_u"]).max()), 0.0, 1e-8,
                        par, absolute=True),
            Measurement("pressure", float(np.abs(res["liquid_p"] - base["liquid_p"]).max()
                                          / np.abs(base["liquid_p"]).max()), 0.0, 1e-8, par,
                        absolute=True),
        ]
    return out


# -- packed and fluidized beds ------------------------------------------------------------
def ergun_gradient(u: float, porosity: float, d: float) -> float:
    """Ergun's pressure gradient (Pa/m) at superficial velocity ``u`` (m/s)."""
    c = 1.0 - porosity
    return (150.0 * MU * u * c**2 / (porosity**3 * d**2)
            + 1.75 * RHO_F * u * abs(u) * c / (porosity**3 * d))


def superficial_velocity(liquid) -> float:
    """Σ Φ u_x V / Σ V over the pipe (m/s): the mean axial superficial velocity."""
    g = liquid.g
    vol = g.volume[g.owned]
    flux = (liquid.liquid_fraction[g.owned] * liquid.u[0, g.owned] * vol).sum()
    return float(liquid.ex.sum(flux) / liquid.ex.sum(vol.sum()))


def filled_pipe(grid, diameter: float, count: int, seed: int = 2, tries: int = 1500,
                floor: float | None = None, band: float = 0.0) -> np.ndarray:
    """(count, 3) centres of equal spheres placed at random without overlap in the pipe.

    Candidates are area-uniform over the section; along x uniform over the whole period,
    or with ``floor`` (m) resting on a plane there: the lowest point at most ``band`` (m)
    above it. Many tries give a loose random packing.
    """
    from solver.dem.insertion import random_insertion
    from solver.grid.walls import inscribed_radius

    radius = inscribed_radius(grid)
    r = np.full(count, 0.5 * diameter)

    def sampler(rad, n_try, g):
        n = len(rad)
        rho = (radius - rad)[:, None] * np.sqrt(g.random((n, n_try)))
        th = 2.0 * np.pi * g.random((n, n_try))
        x = (grid.length * g.random((n, n_try)) if floor is None
             else floor + rad[:, None] + band * g.random((n, n_try)))
        return np.stack([x, rho * np.cos(th), rho * np.sin(th)], axis=-1)

    pos, ok = random_insertion(r, sampler, np.array([0.0, -radius, -radius]),
                               np.array([grid.length, radius, radius]),
                               np.random.default_rng(seed), tries=tries,
                               periodic=(True, False, False))
    if not ok.all():
        where = "in the pipe" if floor is None else "above the floor"
        raise ValueError(f"particles: only {int(ok.sum())} of {count} fit {where}")
    return pos


def core_porosity(pos: np.ndarray, diameter: float, length: float, core: float,
                  samples: int = 400_000) -> float:
    """Porosity of the spheres within radius ``core`` (m) of the axis, by point sampling.

    ``samples`` points uniform in the core cylinder (periodic along x): the standard error
    of the solid fraction is √(C(1−C)/samples), 7e-4 at C = 0.3 with the default.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    r = core * np.sqrt(rng.uniform(size=samples))
    th = rng.uniform(0.0, 2 * np.pi, samples)
    pts = np.column_stack([rng.uniform(0.0, length, samples), r * np.cos(th), r * np.sin(th)])
    pos = pos.copy()
    pos[:, 0] = np.mod(pos[:, 0], length)
    images = np.concatenate([pos, pos + [length, 0, 0], pos - [length, 0, 0]])
    dist, _ = cKDTree(images).query(pts)
    return float(1.0 - np.mean(dist < 0.5 * diameter))


@validation_case("ergun", reduced={"velocities": (0.004, 0.02)},
                 velocities=(0.001, 0.004, 0.01, 0.02), diameter=3e-3, particles=3300,
                 relax_times=8.0, core=0.012)
def ergun(velocities: tuple, diameter: float, particles: int, relax_times: float,
          core: float) -> list[Measurement]:
    """Steady flow through a fixed random bed filling the pipe: pressure drop vs Ergun.

    ``particles`` spheres of ``diameter`` placed at random without overlap through the
    whole periodic pipe (a loose random packing, ε ≈ 0.71 in the core) and held fixed
    (zero inverse mass), gravity off. For each target superficial velocity the drive is
    set to Ergun's gradient there, ρf F = Δp/L (the axially periodic bed has no other
    mean pressure gradient), and the liquid run to steady state (``relax_times`` of
    ρf ε²/β). Compared: ρf F against Ergun's gradient at the superficial velocity reached
    in the core (r < ``core``, volume mean of Φ u_x) and the core's geometric porosity,
    within 10% (issue). The core, because a pipe only 17 grains wide has a loose annulus
    at the wall (solid fraction 0.15 in the outer 2.5 mm against 0.29 inside) whose flow
    the no-slip wall limits; Ergun describes the uniform bed inside. Ergun's gradient
    changes by ~10% per 1% of porosity here, so the porosity is the exact geometric one
    (point sampling, :func:`core_porosity`), not the smoothed field's.
    """
    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species
    from solver.fluid.solver import FluidConfig, uniform_drive
    from solver.model import Model

    grid = pipe()
    species = [Species(diameter, 2000.0)]
    pos = filled_pipe(grid, diameter, particles)
    idx = np.zeros(particles, dtype=np.int64)
    eps_core = core_porosity(pos, diameter, grid.length, core)
    v_pipe = float(np.pi * (0.5 * reference.PIPE_DIAMETER) ** 2 * grid.length)
    eps_mean = 1.0 - particles * math.pi / 6.0 * diameter**3 / v_pipe
    out = []
    for u_target in velocities:
        grad = ergun_gradient(u_target, eps_core, diameter)
        beta = 150.0 * (1 - eps_core) ** 2 * MU / (eps_core * diameter**2)
        dt_f = RHO_F * eps_core**2 / beta / 15.0
        model = Model.coupled(grid, species, ContactModel(), fluid_config=FluidConfig(),
                              drive=uniform_drive(lambda t, f=grad / RHO_F: f),
                              gravity=(0.0, 0.0, 0.0), dem_dt=dt_f,
                              coupling=CouplingConfig(substeps=1, force_updates=1))
        dem = model.particles
        dem.add_particles(pos, idx)
        dem.inv_mass_s[:] = 0.0        # a fixed bed
        dem.inv_inertia_s[:] = 0.0
        model.advance(int(relax_times * 15))
        liquid = model.liquid
        g = liquid.g
        vol = g.volume[g.owned]
        inside = np.hypot(g.x[1, g.owned], g.x[2, g.owned]) < core
        flux = (liquid.liquid_fraction[g.owned] * liquid.u[0, g.owned] * vol)[inside].sum()
        u_core = float(liquid.ex.sum(flux) / liquid.ex.sum(vol[inside].sum()))
        out.append(Measurement("pressure_gradient", grad,
                               ergun_gradient(u_core, eps_core, diameter), 0.10,
                               {"u_target": u_target, "u_core": u_core,
                                "u_pipe": superficial_velocity(liquid),
                                "porosity_core": eps_core, "porosity_pipe": eps_mean,
                                "re_p": RHO_F * u_core * diameter / MU}))
    return out


# -- the phase-concurrent layout ----------------------------------------------------------
def _liquid_root(comm) -> int:
    """World rank of liquid rank 0 in the concurrent layout (the second half's first)."""
    return 0 if comm is None else comm.Get_size() // 2


def bed_result(model, comm) -> dict[str, np.ndarray] | None:
    """Particles and liquid of the check bed ``model`` gathered on world rank 0 (collective);
    None else.

    Keys: ``particle_<gid, species, radius, pos, vel, omega, force>`` (sorted by gid),
    ``liquid_u`` (n_axial, nj, nk, 3) m/s, ``liquid_p`` (n_axial, nj, nk) Pa, ``time``,
    and ``rank_clock`` (ranks, 3): every rank's model time (s), step count and
    particle count, as the model answers on that rank.
    """
    rank = 0 if comm is None else comm.Get_rank()
    liquid = None
    if model.liquid is not None:
        lq = model.liquid
        own = lq.g.owned
        liquid = {"u": lq.ex.gather(np.ascontiguousarray(np.moveaxis(lq.u[:, own], 0, -1))),
                  "p": lq.ex.gather(np.ascontiguousarray(lq.p[own]))}
    parts = None if model.particles is None else model.particles.gather()
    root = _liquid_root(comm)
    if model.coupling is not None and model.coupling.phases_split and root != 0:
        # the liquid lives on other ranks than rank 0: its liquid rank 0 sends it over
        if rank == root:
            comm.send(liquid, dest=0, tag=41)
        elif rank == 0:
            liquid = comm.recv(source=root, tag=41)
    clock = [model.time, model.step_count, model.n_particles]
    clocks = [clock] if comm is None else comm.gather(clock, root=0)
    if rank != 0:
        return None
    out = {f"particle_{k}": v for k, v in parts.items()}
    out.update({f"liquid_{k}": v for k, v in liquid.items()})
    out["time"] = np.array(clock[0])
    out["rank_clock"] = np.array(clocks, dtype=float)
    return out


def serial_bed_result(steps: int, time_coupling: str) -> dict[str, np.ndarray]:
    """The check bed on one rank, in process, after ``steps`` liquid steps (keys as
    :func:`bed_result`, and ``particle_pos0``)."""
    model = bed_model(None, time_coupling=time_coupling)
    start = model.particles.gather()["pos"]
    model.advance(steps)
    out = bed_result(model, None)
    out["particle_pos0"] = start
    return out


def bed_differences(res: dict[str, np.ndarray], base: dict[str, np.ndarray]
                    ) -> dict[str, float]:
    """Relative differences of a check-bed run from a reference run of it.

    positions: max over particles of |x − x_ref| over the reference's largest
    displacement; velocities: the same over its largest speed; liquid_velocity,
    pressure: max |f − f_ref| / max |f_ref| over the nodes.
    """
    if not np.array_equal(res["particle_gid"], base["particle_gid"]):
        raise AssertionError("the runs hold different particles")
    scale_x = np.abs(base["particle_pos"] - base["particle_pos0"]).max()
    return {
        "positions": float(np.abs(res["particle_pos"] - base["particle_pos"]).max() / scale_x),
        "velocities": float(np.abs(res["particle_vel"] - base["particle_vel"]).max()
                            / np.abs(base["particle_vel"]).max()),
        "liquid_velocity": float(np.abs(res["liquid_u"] - base["liquid_u"]).max()
                                 / np.abs(base["liquid_u"]).max()),
        "pressure": float(np.abs(res["liquid_p"] - base["liquid_p"]).max()
                          / np.abs(base["liquid_p"]).max()),
    }


@validation_case("decomposition-concurrent", reduced={"ranks": (2,), "steps": 20},
                 ranks=(2, 4), steps=40)
def decomposition_concurrent(ranks: tuple[int, ...], steps: int) -> list[Measurement]:
    """The phase-concurrent layout equals the serial lagged coupling to 1e-8.

    The check bed (:func:`bed_model`, 90 grains falling into the driven liquid) with the
    lagged time coupling on one rank (in process) and in the concurrent layout on each of
    ``ranks`` (half particle ranks, half liquid ranks; 4 ranks oversubscribe this
    machine), after ``steps`` liquid steps (50 DEM steps each): positions, velocities,
    liquid velocity and pressure as in :func:`bed_differences`, within 1e-8 (the issue's
    limit; on 1 + 1 ranks the arithmetic is the serial one, with 2 + 2 only the order of
    sums differs). And, to show the comparison tells the time couplings apart, the
    concurrent run must be further than 1e-6 in particle velocity from the serial
    *sequential* run (the lag moves the grains measurably in this time).
    """
    lagged = serial_bed_result(steps, "lagged")
    sequential = serial_bed_result(steps, "sequential")
    out = []
    for r in ranks:
        res = _mpi_npz(r, "run", "--steps", str(steps), timeout=900.0,
                       module="solver.validation.mpi.concurrent")
        par = {"ranks": r, "steps": steps, "layout": "concurrent"}
        for name, value in bed_differences(res, lagged).items():
            out.append(Measurement(name, value, 0.0, 1e-8, par, absolute=True))
        gap = bed_differences(res, sequential)
        out.append(Measurement("velocities_vs_sequential", gap["velocities"], 0.0, 1e-6,
                               {**par, **{f"{k}_vs_sequential": v for k, v in gap.items()}},
                               passed_override=gap["velocities"] > 1e-6))
    return out


# -- fluidization -------------------------------------------------------------------------
def wen_yu_velocity(d: float, rho_p: float) -> float:
    """Wen & Yu's (1966) minimum fluidization velocity (m/s) of spheres of ``d`` (m).

    Re_mf = √(33.7² + 0.0408 Ar) − 33.7 with Ar = ρf (ρp − ρf) g d³ / μ².
    """
    ar = RHO_F * (rho_p - RHO_F) * G * d**3 / MU**2
    return (math.sqrt(33.7**2 + 0.0408 * ar) - 33.7) * MU / (RHO_F * d)


def ergun_velocity(d: float, rho_p: float, porosity: float, wall: float = 1.0) -> float:
    """Superficial velocity (m/s) at which Ergun's gradient carries the bed's buoyant
    weight per volume, (1 − ε)(ρp − ρf) g: the U_mf Ergun gives at this porosity.

    ``wall``: Mehta & Hawley's (1969) factor A_w = 1 + 2d / (3D(1 − ε)) of a column of
    diameter D (the wall's share of the wetted surface), which multiplies the viscous
    term by A_w² and the inertial one by A_w; 1 for an unbounded bed.
    """
    c = 1.0 - porosity
    weight = c * (rho_p - RHO_F) * G

    def excess(u):
        return (150.0 * wall**2 * MU * u * c**2 / (porosity**3 * d**2)
                + 1.75 * wall * RHO_F * u * u * c / (porosity**3 * d) - weight)

    return brentq(excess, 1e-9, 10.0)


class VelocityControl:
    """The drive F(t) e_x (m/s²) that holds the liquid's superficial velocity at a target.

    A PI controller updated once per liquid step Δt from the measured U:
    F = I + k_p (U* − U)/Δt, I += k_i (U* − U)/Δt. Proportional action is needed: once
    the bed is fluidized the mixture has almost nothing holding it back (wall shear only),
    so for F the column is an integrator, and a purely integral controller on an integrator
    oscillates with growing amplitude (seen in a trial with I only: U swung by tens of
    U_mf within 0.4 s). With k_p = 0.5, k_i = 0.05 the loop on a unit integrator has poles
    0.86 and 0.64 per step; on the fixed bed it holds U to 1e-4 of the target.

    The same object must be the liquid's drive and the particles' (``Model.coupled(...,
    drive=...)``): the particles feel ρf V_p F through the pressure-gradient force, and the
    coupling keeps the drive it was built with.
    """

    def __init__(self, gain_p: float = 0.5, gain_i: float = 0.05):
        self.gain_p, self.gain_i = gain_p, gain_i
        self.target = 0.0
        self.force = 0.0
        self.integral = 0.0

    def __call__(self, t: float) -> np.ndarray:
        return np.array([self.force, 0.0, 0.0])

    def update(self, u: float, dt: float) -> None:
        """After a liquid step of ``dt`` (s) that reached superficial velocity ``u`` (m/s)."""
        err = (self.target - u) / dt
        self.integral += self.gain_i * err
        self.force = self.integral + self.gain_p * err


def discharge_velocity(liquid, dx: float) -> float:
    """Q / A (m/s): the axial face fluxes over all planes per the pipe's volume (``dx`` the
    axial spacing, m), collective. The face fluxes are the discharge that continuity holds
    exactly; the node velocities' Σ Φ u V (``superficial_velocity``, in the levels'
    ``u_nodes_end``) differ from it by 0.5–1% here, next to the bed's jumps of Φ."""
    g = liquid.g
    flux = liquid.ex.sum(float(liquid.flux[0][g.owned].sum()))
    return float(flux * dx / liquid.ex.sum(float(g.volume[g.owned].sum())))


def slab_porosity(pos: np.ndarray, d: float, radius: float, lo: float, hi: float,
                  samples: int = 400_000) -> float:
    """Porosity of equal spheres (centres ``pos``, diameter ``d``, m) in the slab
    lo < x < hi of the cylinder of ``radius`` (m) about the axis, by point sampling
    (standard error of the solid fraction √(C(1−C)/samples), 8e-4 with the default)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    r = radius * np.sqrt(rng.uniform(size=samples))
    th = rng.uniform(0.0, 2 * np.pi, samples)
    pts = np.column_stack([rng.uniform(lo, hi, samples), r * np.cos(th), r * np.sin(th)])
    dist, _ = cKDTree(pos).query(pts)
    return float(1.0 - np.mean(dist < 0.5 * d))


def column_grid(diameter: float, length: float, n_axial: int, n_cross: int):
    """The column: the periodic pipe grid with uniform section spacing (no wall clustering).

    No wall clustering, because the flow is laminar Darcy flow with no wall layer to
    resolve, and clustered cells (0.5 mm at the wall, a fifth of the kernel) carry a slow
    node-scale flow next to the wall that the kernel-smoothed drag cannot damp: in a
    trial on that grid the fixed bed's pressure drop crept up by 20% over 0.4 s, against
    steady within 0.1 s on the uniform section (both ending within 2.5%).
    """
    from solver.grid.pipe import make_pipe

    return make_pipe(diameter=diameter, length=length, n_axial=n_axial, n_cross=n_cross,
                     first_cell=None)


def settled_bed(grid, species, contact, count: int, floor, floor_x: float, seed: int):
    """A bed of ``count`` grains of species 0 settled on the floor, DEM only (DemState).

    Random non-overlapping centres in a 75 mm band above the floor at ``floor_x`` (m),
    settled under the buoyancy-reduced gravity g (ρp − ρf)/ρp along −x (the liquid's
    hydrostatic buoyancy, which the coupled run adds as a force) with the column's walls
    and floor, until at rest (``solver.simulation.settle``).
    """
    from solver.dem.insertion import rest_threshold
    from solver.dem.particles import ParticleBox
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.grid.walls import wall_quads
    from solver.simulation import settle

    sp = species[0]
    pos = filled_pipe(grid, sp.diameter, count, seed, tries=300, floor=floor_x, band=0.075)
    g_reduced = G * (sp.density - RHO_F) / sp.density
    dem = DemSystem(species, contact, ParticleBox(0.0, grid.length),
                    walls=WallMesh.merge(WallMesh(*wall_quads(grid)), floor),
                    gravity=(-g_reduced, 0.0, 0.0))
    dem.add_particles(pos, np.zeros(count, dtype=np.int64))
    settle(dem, ke_per_particle=rest_threshold(species), max_time=1.0)
    return dem.state()


@validation_case("fluidization",
                 reduced={"fixed": (0.5, 0.8), "fluidized": (1.5,), "level_time": 0.1},
                 fixed=(0.4, 0.6, 0.8), fluidized=(1.4, 1.8), level_time=0.2,
                 diameter=2e-3, density=2000.0, particles=2000, distributor=7e-3,
                 friction=0.2, liquid_step=1.1e-3, seed=1)
def fluidization(fixed: tuple, fluidized: tuple, level_time: float, diameter: float,
                 density: float, particles: int, distributor: float, friction: float,
                 liquid_step: float, seed: int) -> list[Measurement]:
    """An upward flow lifts a bed in a column at Wen–Yu's U_mf; ΔP then stays at W'/A.

    Column: a pipe of 25 mm, periodic over 90 mm (32 x 16 cells, uniform section,
    :func:`column_grid`), gravity along −x, a floor for the particles only at x = 4 mm
    (the liquid flows through it). ``particles`` grains of ``diameter`` and ``density``
    are settled on it (:func:`settled_bed`; grain friction ``friction``, wall friction 0:
    a 12-grain-wide column would hold part of the bed on its wall); the grains with
    centres less than ``distributor`` above the floor are then held fixed, a porous
    distributor of the bed's own packing. Why: the smoothing kernel does not see the
    floor, so grains next to it spread part of their solid through it, see a looser bed
    and less drag; a trial bed resting on the bare floor left 7% of its weight on it
    when fluidized. Above the held layer Φ is the packing's (held grains are not counted).

    The drive holds the superficial velocity (:class:`VelocityControl`,
    :func:`discharge_velocity`) at each level U/U_mf,WY of ``fixed``, then of
    ``fluidized``, for ``level_time`` each. ΔP is the hydrodynamic force on the mobile
    grains, Σ (ext_force_x − ρf V_p g) (every fluid force less the hydrostatic buoyancy:
    ΔP A in a bed), over their buoyant weight W' = Σ (ρp − ρf) V_p g, averaged over each
    level's second half. U_mf is where the Ergun-form fit ΔP/W' = a U + b U² through the
    fixed-bed levels reaches 1.

    Checks:

    - U_mf within 15% of Wen–Yu (issue). Wen–Yu's constants, 1/ε³ ≈ 14 and
      (1 − ε)/ε³ ≈ 11 for spheres, stand for ε_mf ≈ 0.38–0.42, and U_mf changes ~6% per
      0.01 of porosity, so the bed must be packed like theirs: grain friction 0.2 (glass
      in water) settles it to ε ≈ 0.41 (:func:`slab_porosity` between 2 d above the floor
      and 2 d below the top); with the DEM's usual 0.5, ε ≈ 0.42 and U_mf comes out 8%
      higher. The column is only 12.5 grains wide: its wall adds wetted surface (and the
      no-slip wall is resolved), so U_mf is ~10% below Ergun's at the same porosity
      (Mehta–Hawley), which Wen–Yu's wide columns do not have; both are in the params.
    - The plateau: the mean ΔP/W' over the fluidized levels within 5% of 1. By momentum
      the rest is what supports the mobile grains: the distributor carries the grains
      that touch the wall just above it (their liquid velocity is interpolated toward
      the no-slip wall node up to 1.9 mm away, too slow to lift them: 1–3.5% of W', growing
      with U, in ``support_over_weight``), and the bed's mean deceleration as its
      expansion slows (< 1%).
    - The fixed-bed levels are fixed: the mobile grains' mean height moved by less than
      0.05 d there (a fluidized level lifts it by 0.45 d and more), so the fit has
      fixed-bed points only.
    """
    from time import perf_counter

    from solver.coupling.coupled import CouplingConfig
    from solver.dem.contact import ContactModel, Species, default_time_step, pair_tables
    from solver.dem.particles import DemState
    from solver.dem.walls import plane_wall
    from solver.fluid.solver import FluidConfig
    from solver.grid.walls import inscribed_radius
    from solver.model import Model

    wall_start = perf_counter()
    col_d, col_l = 0.025, 0.09
    grid = column_grid(col_d, col_l, 32, 16)
    radius = inscribed_radius(grid)
    floor_x = 4e-3
    half = 0.5 * col_d + 1e-3
    floor = plane_wall([floor_x, -half, -half], [0.0, 2 * half, 0.0], [0.0, 0.0, 2 * half],
                       8, 8)
    # k_n 500 N/m: the bed's weight overlaps contacts by ~0.1% of d, collisions at these
    # speeds by less. With the default 5000 N/m a fixed bed at a 1.1 ms liquid step kept
    # oscillating (ΔP/W' ± 0.04 about 0.30, steady at 0.56 ms), and it needs 3.2x the
    # DEM steps; with 500 N/m it is steady at 1.1 ms
    contact = ContactModel(k_n=500.0, friction=friction, friction_wall=0.0)
    # species 1: the same grain, held fixed (the distributor)
    species = [Species(diameter, density, "bed"), Species(diameter, density, "distributor")]
    state = settled_bed(grid, species, contact, particles, floor, floor_x, seed)
    pos = state.fields["pos"]
    held = pos[:, 0] < floor_x + distributor
    fields = {k: v.copy() for k, v in state.fields.items()}
    fields["species"] = held.astype(np.int64)
    for name in ("vel", "vel_c", "omega", "omega_c"):
        fields[name][held] = 0.0        # held grains keep their velocity: none
    top = float(pos[:, 0].max()) + 0.5 * diameter
    porosity = slab_porosity(pos, diameter, radius, floor_x + 2 * diameter, top - 2 * diameter)

    u_mf_wy = wen_yu_velocity(diameter, density)
    control = VelocityControl()
    dem_dt = default_time_step(pair_tables(species, contact))
    # 1.1 ms liquid steps (U_mf 1.5% above the 0.56 ms result, the fixed-bed ΔP 2% below),
    # two force updates each: the grains' drag relaxation time is ~50 ms
    substeps = max(2, 2 * round(liquid_step / dem_dt / 2))
    model = Model.coupled(grid, species, contact, fluid_config=FluidConfig(), drive=control,
                          gravity=(-G, 0.0, 0.0), dem_dt=dem_dt, extra_walls=floor,
                          coupling=CouplingConfig(substeps=substeps, force_updates=2,
                                                  bandwidth=2.5e-3))
    dem, liquid = model.particles, model.liquid
    dem.inv_mass_s[1] = 0.0
    dem.inv_inertia_s[1] = 0.0
    dem.restore(DemState(0.0, 0, fields))
    vp = math.pi / 6.0 * diameter**3
    mobile = int(np.count_nonzero(~held))
    weight = mobile * (density - RHO_F) * vp * G
    dt_f = model.coupling.dt
    dx = grid.length / grid.n_axial
    steps = int(round(level_time / dt_f))

    def observe():
        p = dem.p
        n = p.n_own
        m = p.species[:n] == 0
        hyd = float(dem.topo.sum(np.array([(p.ext_force[:n, 0][m] - RHO_F * vp * G).sum()]))[0])
        # the mobile grains' contacts with the held ones and the floor (their own cancel)
        contact_x = p.force_out[:n, 0][m] + dem.mass_s[0] * G - p.ext_force[:n, 0][m]
        sup = float(dem.topo.sum(np.array([contact_x.sum()]))[0])
        h = float(dem.topo.sum(np.array([p.pos[:n, 0][m].sum()]))[0]) / mobile
        return hyd / weight, sup / weight, h

    g = liquid.g
    x_nodes, vol = g.x[0][g.owned], g.volume[g.owned]
    in_slab = (x_nodes > floor_x + 2 * diameter) & (x_nodes < top - 2 * diameter)

    def smoothed_porosity():
        """The volume mean of the liquid's Φ over the porosity's slab (what drag sees)."""
        phi_v = (liquid.liquid_fraction[g.owned] * vol)[in_slab].sum()
        return float(liquid.ex.sum(float(phi_v)) / liquid.ex.sum(float(vol[in_slab].sum())))

    h0 = observe()[2]
    levels = []
    phi_bed = math.nan
    for kind, level in [("fixed", u) for u in fixed] + [("fluidized", u) for u in fluidized]:
        if kind == "fluidized" and math.isnan(phi_bed):
            phi_bed = smoothed_porosity()
        control.target = level * u_mf_wy
        rec = []
        for _ in range(steps):
            model.advance(1)
            u = discharge_velocity(liquid, dx)
            control.update(u, dt_f)
            rec.append((u, *observe()))
        r = np.array(rec[steps // 2:])
        levels.append({"kind": kind, "level": level, "u": float(r[:, 0].mean()),
                       "u_nodes_end": superficial_velocity(liquid),
                       "dp_over_weight": float(r[:, 1].mean()),
                       "dp_spread": float(r[:, 1].std()),
                       "support_over_weight": float(r[:, 2].mean()),
                       "rise_over_d": float((r[-1, 3] - h0) / diameter)})
    fix = [lv for lv in levels if lv["kind"] == "fixed"]
    flu = [lv for lv in levels if lv["kind"] == "fluidized"]
    u_fix = np.array([lv["u"] for lv in fix])
    dp_fix = np.array([lv["dp_over_weight"] for lv in fix])
    (a, b), *_ = np.linalg.lstsq(np.column_stack([u_fix, u_fix**2]), dp_fix, rcond=None)
    roots = np.roots([b, a, -1.0])
    positive = roots[(np.abs(roots.imag) < 1e-12) & (roots.real > 0.0)].real
    u_mf = float(positive.min()) if positive.size else math.nan
    plateau = float(np.mean([lv["dp_over_weight"] for lv in flu]))
    wall = 1.0 + 2.0 * diameter / (3.0 * col_d * (1.0 - porosity))
    par = {"u_mf_wen_yu": u_mf_wy,
           "u_mf_ergun_at_porosity": ergun_velocity(diameter, density, porosity),
           "u_mf_ergun_mehta_hawley": ergun_velocity(diameter, density, porosity, wall),
           "porosity": porosity, "porosity_smoothed": phi_bed, "fit_a": float(a),
           "fit_b": float(b), "levels": levels, "mobile": mobile,
           "held": int(np.count_nonzero(held)), "dt_f": dt_f, "substeps": substeps,
           "timers": dict(model.coupling.timers),
           "wall_time": perf_counter() - wall_start}
    return [Measurement("minimum_fluidization_velocity", u_mf, u_mf_wy, 0.15, par),
            Measurement("plateau", plateau, 1.0, 0.05, {"levels": [lv["level"] for lv in flu]}),
            Measurement("fixed_bed_rise", max(abs(lv["rise_over_d"]) for lv in fix), 0.0, 0.05,
                        {"levels": [lv["level"] for lv in fix]}, absolute=True)]
