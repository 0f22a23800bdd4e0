"""FluidSolver behaviour on the analytic affine duct (fast, no grid package)."""

import numpy as np
import pytest

from solver.fluid.geometry import affine_box
from solver.fluid.solver import FluidConfig, FluidSolver, uniform_drive
from solver.parallel.halo import PeriodicExchange


def _duct(drive, shear=0.2):
    g = affine_box(6, 9, 9, (0.03, 0.02, 0.02), shear=shear, halo=3)
    return FluidSolver(g, PeriodicExchange(g.ni, g.halo), FluidConfig(nu=1e-4), drive)


@pytest.mark.parametrize("liquid_fraction", [1.0, 0.6])
def test_momentum_source_equals_body_force(liquid_fraction):
    # R / (rho Phi) enters like F: a uniform R = rho Phi F e_x must give the same flow
    # (to round-off) as the drive F, also in a uniformly packed region (Phi < 1).
    a = _duct(uniform_drive(lambda t: 0.3))
    b = _duct(None)
    for s in (a, b):
        s.set_liquid_fraction(np.full(s.g.shape, liquid_fraction))
    b.source[0] = b.cfg.rho * liquid_fraction * 0.3
    for _ in range(3):
        a.step(0.05)
        b.step(0.05)
    assert np.abs(a.u[0]).max() > 0.01
    np.testing.assert_allclose(b.u, a.u, atol=1e-12 * np.abs(a.u).max())


def test_cfl_time_step_and_axial_halo_limit():
    s = _duct(None)
    u = np.zeros_like(s.u)
    u[0] = 0.2  # 0.2 m/s over dx = 5 mm -> 40 lattice units/s axially
    s.set_velocity(u)
    dt = s.stable_dt()
    # cfl = 1 and the halo limit (3 - 1.5) = 1.5 cells: the CFL limit is the tighter one
    assert dt == pytest.approx(1.0 / 40.0)
    with pytest.raises(RuntimeError, match="exceeds the halo"):
        s.step(dt=3.0 / 40.0)  # 3 cells per step cannot be served by a halo of 3


def test_projection_removes_divergence_of_a_random_field():
    # A random (non-solenoidal) velocity: after one step the corrected face fluxes are
    # divergence-free to the solver tolerance relative to the gross cell flux.
    s = _duct(None, shear=0.4)
    rng = np.random.default_rng(0)
    s.set_velocity(1e-3 * rng.standard_normal(s.u.shape))
    info = s.step(0.01)
    assert info.pressure_iterations >= 1
    assert info.continuity_residual < 1e-8
    assert info.pressure_residual < 1e-8


def test_oscillating_drive_gives_plug_flow_bulk_velocity():
    # Inviscid limit (nu tiny, a few steps): u = int F dt = U0 sin(omega t) in the core.
    from solver.fluid.solver import oscillating_drive

    g = affine_box(4, 9, 9, (0.02, 0.02, 0.02), halo=3)
    s = FluidSolver(g, PeriodicExchange(g.ni, 3), FluidConfig(nu=1e-12),
                    oscillating_drive(0.15, 0.18))
    dt = 0.18 / 200
    for _ in range(25):
        s.step(dt)
    w = 2 * np.pi / 0.18
    # midpoint-rule forcing: error O((w dt)^2) ~ 1e-3 relative
    assert s.u[0, 4, 4, 4] == pytest.approx(0.15 * np.sin(w * s.t), rel=2e-3)
