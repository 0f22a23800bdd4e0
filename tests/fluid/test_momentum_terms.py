"""The liquid's axial momentum balance of a step, term by term (FluidSolver), on the
analytic affine duct: the terms add up to the momentum change the step made."""

import numpy as np
import pytest

from solver.fluid.geometry import affine_box
from solver.fluid.solver import MOMENTUM_TERMS, FluidConfig, FluidSolver, uniform_drive
from solver.parallel.halo import PeriodicExchange

FORCES = ("drive", "wall", "particles", "pressure", "transpose", "advection", "viscous")


def _stirred_duct(turbulence: str) -> FluidSolver:
    """A sheared duct under a drive, with a liquid fraction and a momentum source that vary
    in space (a 'bed' in its lower half) and a random start: every term is at work."""
    g = affine_box(6, 9, 9, (0.03, 0.02, 0.02), shear=0.2, halo=3)
    cfg = FluidConfig(nu=1e-4, turbulence=turbulence,
                      theta=1.0 if turbulence == "k-epsilon" else 0.5)
    s = FluidSolver(g, PeriodicExchange(g.ni, g.halo), cfg, uniform_drive(lambda t: 0.5))
    z = g.x[2]
    low = z < np.median(z)
    phi = np.where(low, 0.6 + 0.1 * np.cos(2 * np.pi * g.x[0] / 0.03), 1.0)
    s.set_liquid_fraction(phi)
    rng = np.random.default_rng(1)
    u = np.zeros_like(s.u)
    u[0] = 0.05 + 0.01 * rng.standard_normal(s.u.shape[1:])
    u[1:] = 0.005 * rng.standard_normal((2,) + s.u.shape[1:])
    s.set_velocity(u)
    if s.turbulent:
        s.k[:] = 1e-4
        s.eps[:] = 1e-3
    s.source[0] = np.where(low, -20.0, 0.0)          # N/m³: a drag on the 'bed'
    return s


@pytest.mark.parametrize("turbulence", ["laminar", "k-epsilon"])
def test_the_terms_add_up_to_the_momentum_change_of_the_step(turbulence):
    """Σ m (u^{n+1} − u^n)/Δt is the sum of the terms to the diffusion solve's tolerance
    (BiCGSTAB to 1e-10 relative: measured residuals of ~1e-12 of the largest term; 1e-8
    leaves margin), over the whole duct and over a sub-region; the interior viscous fluxes
    cancel over the whole duct (round-off) but not over a sub-region, where they are the
    flux through its boundary."""
    s = _stirred_duct(turbulence)
    assert s.axial_momentum_terms() is None              # no step yet
    upper = s.g.x[2] > np.median(s.g.x[2])
    for _ in range(3):
        phi = s.liquid_fraction.copy()
        phi[s.i0:s.i1] *= 1.0 - 0.01 * (s.g.x[2][s.i0:s.i1] < np.median(s.g.x[2]))
        s.fill(phi)
        m_before = s.axial_momentum()
        s.step(2e-3, liquid_fraction_new=phi)
        for nodes in (None, upper):
            t = s.axial_momentum_terms(nodes)
            assert set(t) == set(MOMENTUM_TERMS)
            scale = max(abs(t[k]) for k in FORCES)
            assert abs(t["momentum_rate"] - sum(t[k] for k in FORCES)) < 1e-8 * scale, t
        whole = s.axial_momentum_terms()
        assert abs(whole["viscous"]) < 1e-10 * abs(whole["drive"])
        assert abs(s.axial_momentum_terms(upper)["viscous"]) > 1e-4 * abs(whole["drive"])
        # the stored momentum's change is the momentum_change_rate, to round-off
        change = (s.axial_momentum() - m_before) / 2e-3
        assert whole["momentum_change_rate"] == pytest.approx(change, rel=1e-10)
        # the wall holds the flow back, the drive pushes it with ρ F Σ m
        assert whole["wall"] < 0.0
        m = s.liquid_fraction * s.vol
        if s.walls is not None:
            m = s.walls.lumped_volume(m)
        assert whole["drive"] == pytest.approx(s.cfg.rho * 0.5 * m[s.interior].sum(),
                                               rel=1e-12)
        assert whole["particles"] == pytest.approx(
            (s.vol * s.source[0])[s.interior].sum(), rel=1e-12)


def test_under_wall_functions_the_wall_term_is_their_drag():
    """Under k–ε the faces to the wall carry no viscous flux: the wall's share is the
    implicit wall drag −ρ Σ c_d u** alone, close to ``momentum_budget``'s loss, which
    takes the velocity after the projection (a 2e-3 s step moves it by ~1%)."""
    s = _stirred_duct("k-epsilon")
    s.step(2e-3)
    t = s.axial_momentum_terms()
    _, loss = s.momentum_budget()
    assert t["wall"] == pytest.approx(-s.cfg.rho * loss, rel=0.05)


@pytest.mark.parametrize("turbulence", ["laminar", "k-epsilon"])
def test_the_particles_implicit_drag_is_in_their_term_and_the_balance_closes(turbulence):
    """With an implicit particle drag K (``particle_drag``, coupling.implicit_drag) in the
    'bed', the particles' term is Σ V R_x − Σ V K u** and the terms still add up (the
    same tolerance as above)."""
    s = _stirred_duct(turbulence)
    low = s.g.x[2] < np.median(s.g.x[2])
    s.particle_drag = np.where(low, 2.0e4, 0.0)            # kg/(m³ s): a packed bed's β
    for _ in range(2):
        s.step(2e-3)
        t = s.axial_momentum_terms()
        scale = max(abs(t[k]) for k in FORCES)
        assert abs(t["momentum_rate"] - sum(t[k] for k in FORCES)) < 1e-8 * scale, t
        u_diffused = s._last_step["u_diffused"][0]
        expected = (s.vol * (s.source[0] - s.particle_drag * u_diffused))[s.interior].sum()
        assert t["particles"] == pytest.approx(expected, rel=1e-12)


def test_an_implicit_particle_drag_damps_every_mode_node_by_node():
    """A uniform K on a liquid at rest but for a grid-scale (node-to-node alternating)
    axial velocity: backward Euler gives each node u/(1 + Δt K/ρ) before the diffusion's
    and the projection's share; the alternating mode, which a kernel-smoothed explicit
    reaction cannot see, decays at least that fast (the viscous term only adds to it)."""
    g = affine_box(8, 9, 9, (0.03, 0.02, 0.02), shear=0.0, halo=3)
    s = FluidSolver(g, PeriodicExchange(g.ni, g.halo), FluidConfig(nu=1e-6, theta=1.0))
    i = np.arange(g.shape[0])[:, None, None]
    j = np.arange(g.shape[1])[None, :, None]
    k = np.arange(g.shape[2])[None, None, :]
    u = np.zeros_like(s.u)
    u[0] = 0.01 * (-1.0) ** (i + j + k)
    s.set_velocity(u)
    inner = s.interior.copy()
    before = np.abs(s.u[0][inner]).max()
    K, dt = 2.0e5, 0.02                   # Δt K/ρ ≈ 4: the mode down to a fifth
    s.particle_drag = np.full(g.shape, K)
    s.step(dt)
    after = np.abs(s.u[0][inner]).max()
    assert after <= before / (1.0 + dt * K / s.cfg.rho) * (1 + 1e-9)
    assert after < 0.25 * before
    # without it the same mode is nearly undamped at ν = 1e-6 m²/s in one step
    s2 = FluidSolver(g, PeriodicExchange(g.ni, g.halo), FluidConfig(nu=1e-6, theta=1.0))
    s2.set_velocity(u)
    s2.step(dt)
    assert np.abs(s2.u[0][inner]).max() > 0.5 * before
