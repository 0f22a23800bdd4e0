"""A reused diffusion preconditioner that no longer converges is rebuilt, not fatal."""

import numpy as np
import pytest

from solver.fluid.solver import FluidConfig
from solver.fluid.viscous import ImplicitDiffusion, face_average
from solver.validation.problems import pipe_grid, single_block


def _diffusion(s, dt, precond=None, maxiter=100, liquid_fraction=None):
    g = s.g
    phi = np.ones(g.shape) if liquid_fraction is None else liquid_fraction
    mu_f = np.zeros((3,) + g.shape)
    face_average(phi * s.cfg.nu, s.i0, s.i1, mu_f)
    return ImplicitDiffusion(g, s.ex, s.cg, mu_f, phi * s.vol, 1.0, dt, maxiter=maxiter,
                             precond=precond)


def test_stale_preconditioner_is_rebuilt_and_the_solve_converges():
    s = single_block(pipe_grid(16, 24), FluidConfig(nu=1e-3), None)
    rng = np.random.default_rng(0)
    f = rng.normal(size=s.g.shape)
    s.fill(f)
    fresh = _diffusion(s, 1e-2)
    # a preconditioner of a very different operator (100x the step, half the liquid)
    stale = _diffusion(s, 1.0, liquid_fraction=np.full(s.g.shape, 0.5)).precond
    d = _diffusion(s, 1e-2, precond=stale, maxiter=4)
    d.reused = False                # as if it were its own: then the failure is reported
    with pytest.raises(RuntimeError, match="did not reach"):
        d.solve(f)
    d = _diffusion(s, 1e-2, precond=stale, maxiter=4)
    assert d.reused
    out = d.solve(f)
    assert not d.reused and d.precond is not stale
    np.testing.assert_allclose(out, fresh.solve(f), rtol=0, atol=1e-8 * np.abs(out).max())
