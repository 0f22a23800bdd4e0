"""The implicit diffusion's choice of preconditioner, when the diagonal is allowed
(``jacobi_below``, off by default): its diagonal where the operator is diagonally dominant
(the reference case's k-epsilon steps), the FFT-mode one otherwise.

The diagonal is checked against the operator's own products on unit vectors, the
diffusion number as a bound on the off-diagonal part, and both preconditioners against
each other on the same solve (they must agree to the solve's tolerance, 1e-10 of the
right-hand side, so 1e-8 of the field is a margin of a hundred)."""

import numpy as np
import pytest

from solver.fluid.krylov import FFTModePreconditioner
from solver.fluid.solver import FluidConfig
from solver.fluid.viscous import (
    JACOBI_BELOW,
    ImplicitDiffusion,
    JacobiPreconditioner,
    face_average,
)
from solver.validation.problems import pipe_grid, single_block


@pytest.fixture(scope="module")
def solver():
    return single_block(pipe_grid(16, 24), FluidConfig(nu=1e-3), None)


def _diffusion(s, dt, jacobi_below=JACOBI_BELOW, **kw):
    g = s.g
    # a liquid fraction that varies (a bed-like layer) so that the diagonal does too
    phi = np.where(g.x[2] < -0.01, 0.45, 1.0)
    mu_f = np.zeros((3,) + g.shape)
    face_average(phi * s.cfg.nu, s.i0, s.i1, mu_f)
    return ImplicitDiffusion(g, s.ex, s.cg, mu_f, phi * s.vol, 1.0, dt,
                             jacobi_below=jacobi_below, **kw)


def _field(s, seed=0):
    f = np.random.default_rng(seed).normal(size=s.g.shape)
    s.fill(f)
    return f


def test_the_diagonal_is_the_operators(solver):
    d = _diffusion(solver, 1e-3)
    diagonal = d._diagonal()[d.i0:d.i1]
    n_owned = diagonal.size
    rng = np.random.default_rng(1)
    interior = np.flatnonzero(~np.broadcast_to(d.wall, diagonal.shape).ravel())
    for node in rng.choice(interior, size=8, replace=False):
        e = np.zeros((1, n_owned))
        e[0, node] = 1.0
        column = d._matvec(e)[0]
        assert column[node] == pytest.approx(diagonal.ravel()[node], rel=1e-12)


def test_the_diffusion_number_bounds_the_off_diagonal_part(solver):
    d = _diffusion(solver, 1e-4)
    diagonal = d._diagonal()[d.i0:d.i1].ravel()
    x = np.random.default_rng(2).uniform(-1.0, 1.0, size=(1, diagonal.size))
    off = d._matvec(x)[0] - diagonal * x[0]
    balance = ~np.broadcast_to(d.wall, d._diagonal()[d.i0:d.i1].shape).ravel()
    ratio = np.abs(off[balance]) / diagonal[balance]
    assert ratio.max() <= d.diffusion_number * (1 + 1e-12)
    assert ratio.max() > 0.1 * d.diffusion_number   # and not a loose one


def test_small_steps_take_the_diagonal_large_ones_the_fft_modes(solver):
    # nu = 1e-3 m^2/s on cells of 1-4 mm: 1e-4 s is diagonally dominant, 1e-3 s is not
    small, large = _diffusion(solver, 1e-4), _diffusion(solver, 1e-3)
    assert small.diffusion_number < JACOBI_BELOW < large.diffusion_number
    assert isinstance(small.precond, JacobiPreconditioner)
    assert isinstance(large.precond, FFTModePreconditioner)
    # 0, the default, switches the diagonal off
    assert isinstance(_diffusion(solver, 1e-4, jacobi_below=0.0).precond,
                      FFTModePreconditioner)
    g = solver.g
    mu_f = np.zeros((3,) + g.shape)
    face_average(np.full(g.shape, solver.cfg.nu), solver.i0, solver.i1, mu_f)
    default = ImplicitDiffusion(g, solver.ex, solver.cg, mu_f, solver.vol, 1.0, 1e-4)
    assert isinstance(default.precond, FFTModePreconditioner)


def test_both_preconditioners_give_the_same_solution(solver):
    f = _field(solver)
    jacobi = _diffusion(solver, 1e-4)
    fft = _diffusion(solver, 1e-4, jacobi_below=0.0)
    assert isinstance(jacobi.precond, JacobiPreconditioner)
    a, b = jacobi.solve(f), fft.solve(f)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-8 * np.abs(b).max())
    # at a diffusion number of a third the diagonal needs a few iterations (4 measured)
    assert 0 < jacobi.iterations <= 10


def test_a_diagonal_that_is_not_enough_falls_back_to_the_fft_modes(solver):
    f = _field(solver, seed=3)
    d = _diffusion(solver, 1e-4, maxiter=1)
    assert isinstance(d.precond, JacobiPreconditioner)
    out = d.solve(f)
    assert isinstance(d.precond, FFTModePreconditioner)
    reference = _diffusion(solver, 1e-4, jacobi_below=0.0).solve(f)
    np.testing.assert_allclose(out, reference, rtol=0, atol=1e-8 * np.abs(reference).max())
