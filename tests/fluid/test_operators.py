"""Discrete operators, viscous terms and the pressure solver on analytic affine grids.

The affine (optionally sheared) box has exact constant metrics, so second-order
operators are exact for quadratic fields and any error is a bug, not truncation.
"""

import numpy as np
import pytest

from solver.fluid.geometry import affine_box
from solver.fluid.operators import divergence, face_flux, face_metric
from solver.fluid.pressure import PressureConfig, PressureSolver
from solver.fluid.viscous import (
    diffusion_stable_dt,
    scalar_diffusion,
    velocity_gradients,
    viscous_divergence,
)
from solver.parallel.halo import PeriodicExchange


@pytest.fixture(params=[0.0, 0.4], ids=["orthogonal", "sheared"])
def box(request):
    return affine_box(6, 9, 11, (0.02, 0.02, 0.03), shear=request.param, halo=3)


def test_uniform_flow_has_zero_divergence(box):
    # GCL: the momentum-interpolated fluxes of a uniform flow telescope on interior cells.
    u = np.zeros((3,) + box.shape)
    u[0], u[1], u[2] = 1.0, 0.5, -0.2
    f = np.zeros_like(u)
    face_flux(u, box.s_x, np.ones(box.shape), box.wj, box.wk, 3, 3 + box.ni, f)
    d = np.zeros(box.shape)
    divergence(f, 3, 3 + box.ni, d)
    scale = np.abs(f).max()
    assert np.abs(d[3:-3, 1:-1, 1:-1]).max() <= 1e-14 * scale


def test_viscous_operator_exact_for_quadratic_velocity(box):
    # div(grad u + grad u^T) = lap u + grad div u; for the field below lap u = (6, 0, 0),
    # div u = 2y, so the exact answer is (6, 2, 0) everywhere (including cross terms of
    # the sheared grid). Interior nodes only; tolerance is round-off of O(1/h^2) sums.
    x, y, z = box.x
    u = np.zeros((3,) + box.shape)
    u[0] = y**2 + 2 * z**2 + x * y
    u[1] = x * z
    u[2] = y * z
    du = np.zeros((3, 3) + box.shape)
    velocity_gradients(u, 1, box.shape[0] - 1, du)
    mu = np.ones((3,) + box.shape)
    out = np.zeros_like(u)
    viscous_divergence(u, du, box.s_x, box.xi_x, mu, box.wj, box.wk, 3, 3 + box.ni, out)
    t = (out / box.volume)[:, 3:-3, 1:-1, 1:-1]
    for a, exact in enumerate((6.0, 2.0, 0.0)):
        assert np.abs(t[a] - exact).max() < 1e-8


def test_scalar_diffusion_exact_for_quadratic(box):
    x, y, z = box.x
    f = np.ascontiguousarray(3 * y**2 - z**2 + y * z)  # laplacian = 6 - 2 = 4
    cg = np.zeros((3, 3) + box.shape)
    face_metric(box.s_x, box.xi_x, np.ones(box.shape), box.wj, box.wk, 3, 3 + box.ni, cg)
    mu = np.ones((3,) + box.shape)
    out = np.zeros(box.shape)
    scalar_diffusion(f, cg, mu, 3, 3 + box.ni, out)
    assert np.abs((out / box.volume)[3:-3, 1:-1, 1:-1] - 4.0).max() < 1e-8
    # the explicit limit is of the order h^2 / (2 d nu) (d = 3 here)
    h = min(0.02 / 6, 0.02 / 8, 0.03 / 10)
    dt = diffusion_stable_dt(cg, mu, box.volume)
    assert 0.1 * h**2 / 6 < dt < 2 * h**2 / 6


def test_pressure_operator_is_divergence_of_face_gradient(box):
    # A = D G by construction: D applied to G phi (as face fluxes) reproduces A phi.
    ex = PeriodicExchange(box.ni, box.halo)
    ps = PressureSolver(box, ex)
    rng = np.random.default_rng(0)
    phi = np.zeros(box.shape)
    phi[3:-3] = rng.standard_normal((box.ni,) + box.shape[1:])
    ex.fill(phi)
    d = np.zeros(box.shape)
    divergence(ps.face_gradient(phi), 3, 3 + box.ni, d)
    np.testing.assert_allclose(d[3:-3].ravel(), ps.matvec(phi[3:-3].ravel()), atol=1e-12)


def test_laplacian_exact_for_quadratic_and_no_checkerboard_null_mode(box):
    ex = PeriodicExchange(box.ni, box.halo)
    ps = PressureSolver(box, ex)
    x, y, z = box.x
    q = y**2 + 0.5 * z**2 - y * z  # laplacian 3, any shear
    lap = ps.matvec(q[3:-3].ravel()).reshape((box.ni,) + box.shape[1:])
    vol = box.volume[3:-3]
    assert np.abs(lap[:, 1:-1, 1:-1] / vol[:, 1:-1, 1:-1] - 3.0).max() < 1e-7
    # an odd-even (checkerboard) pattern is annihilated by the wide central-difference
    # Laplacian; the compact operator must not annihilate it
    i, j, k = np.meshgrid(range(box.ni), range(box.shape[1]), range(box.shape[2]),
                          indexing="ij")
    cb = ((-1.0) ** (i + j + k)).ravel()
    assert np.linalg.norm(ps.matvec(cb)) > 0.1 * np.linalg.norm(ps.A.diagonal() * cb)


def _solve_variable_liquid_fraction(ni, nj, seed=0):
    g = affine_box(ni, nj, nj, (0.05, 0.03, 0.03), shear=0.3, halo=3)
    ex = PeriodicExchange(g.ni, g.halo)
    ps = PressureSolver(g, ex, PressureConfig(tol=1e-8))
    x, y, z = g.x
    # a smooth blob of low liquid fraction (Phi 0.4 .. 1, the range of a particle bed)
    liquid_fraction = 1.0 - 0.6 * np.exp(-(((x - 0.025) / 0.01) ** 2 + ((y - 0.012) / 0.008) ** 2
                              + ((z - 0.01) / 0.008) ** 2))
    ex.fill(liquid_fraction)
    ps.set_liquid_fraction(liquid_fraction)
    rng = np.random.default_rng(seed)
    b = np.sin(2 * np.pi * x / 0.05) * np.cos(np.pi * y / 0.03) + 0.1 * rng.standard_normal(
        x.shape)
    sol, info = ps.solve(b[3:-3].ravel())
    bp = ps.project_rhs(b[3:-3].ravel())
    res = np.linalg.norm(bp - ps.matvec(sol)) / np.linalg.norm(bp)
    return info, res


def test_pressure_solver_exact_preconditioner_for_uniform_liquid_fraction(box):
    ex = PeriodicExchange(box.ni, box.halo)
    ps = PressureSolver(box, ex)
    b = np.random.default_rng(2).standard_normal(ps.nown)
    sol, info = ps.solve(b)
    assert info.iterations == 1
    assert info.residual < 1e-12
    assert abs(sol.sum()) < 1e-10 * np.abs(sol).sum()  # zero-mean representative


def test_pressure_solver_variable_liquid_fraction_reaches_tolerance_with_flat_iterations():
    # The residual is recomputed independently of the solver's own bookkeeping.
    info1, res1 = _solve_variable_liquid_fraction(12, 9)
    info2, res2 = _solve_variable_liquid_fraction(24, 17)
    assert res1 <= 1e-8 and res2 <= 1e-8
    # spectral equivalence to the constant-Phi operator (bounds independent of h): the
    # iteration count must not grow under refinement by more than 2
    assert info2.iterations <= info1.iterations + 2
    assert info1.iterations <= 12
