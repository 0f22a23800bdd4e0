"""Liquid → particle sampling: located fields at particle centres."""

import numpy as np
import pytest

from solver.coupling import sampling as S
from solver.fluid.geometry import from_periodic_grid
from solver.fluid.solver import FluidSolver
from solver.grid.pipe import make_pipe
from solver.parallel.halo import PeriodicExchange


@pytest.fixture(scope="module")
def liquid():
    grid = make_pipe(diameter=0.05, length=0.09, n_axial=24, n_cross=16, first_cell=1e-3)
    block = from_periodic_grid(grid, 3)
    return grid, FluidSolver(block, PeriodicExchange(block.ni, 3))


def test_linear_fields_are_sampled_exactly(liquid):
    """u = A x + c (solid-body rotation plus shear), p linear: every column exact.

    Central node differences and trilinear interpolation are exact for linear fields, so
    u, grad p, the vorticity and (u.grad)u = A (A x + c) are reproduced to round-off
    away from the periodic seam (where a linear field is not periodic), and Phi too.
    """
    grid, s = liquid
    A = np.array([[0.0, -2.0, 1.0], [2.0, 0.0, 0.5], [-1.0, 0.3, 0.0]])
    c = np.array([0.1, -0.05, 0.02])
    x = s.g.x
    s.u[:] = np.einsum("ab,bijk->aijk", A, x) + c[:, None, None, None]
    s.p[:] = 3.0 * x[0] - 2.0 * x[1] + 5.0 * x[2]
    s.liquid_fraction[:] = 0.7 + 2.0 * x[2]
    fields = S.node_fields(s, s.u - 1e-3 * 4.0, dt=1e-3)   # du/dt = 4 m/s^2 each way
    rng = np.random.default_rng(0)
    n = 200
    r = 0.022 * np.sqrt(rng.uniform(size=n))
    th = rng.uniform(0, 2 * np.pi, n)
    pos = np.column_stack([rng.uniform(0.02, 0.07, n), r * np.cos(th), r * np.sin(th)])
    loc = S.ParticleLocator(grid, 0, s.g.ni, s.g.halo)
    cells, xi = loc.locate(pos, np.full(n, -1, dtype=np.int64))
    out = S.sample(fields, loc.local_cells(cells), xi)
    u = pos @ A.T + c
    np.testing.assert_allclose(out[:, S.VELOCITY], u, atol=1e-12)
    np.testing.assert_allclose(out[:, S.PRESSURE_GRADIENT], np.tile([3.0, -2.0, 5.0], (n, 1)),
                               atol=1e-9)
    curl = np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    np.testing.assert_allclose(out[:, S.VORTICITY], np.tile(curl, (n, 1)), atol=1e-9)
    np.testing.assert_allclose(out[:, S.MATERIAL_DERIVATIVE], 4.0 + u @ A.T, atol=1e-9)
    np.testing.assert_allclose(out[:, S.LIQUID_FRACTION], 0.7 + 2.0 * pos[:, 2], atol=1e-12)


def test_warm_start_is_kept_and_a_stale_one_recovers(liquid):
    grid, s = liquid
    loc = S.ParticleLocator(grid, 0, s.g.ni, s.g.halo)
    pos = np.array([[0.01, 0.0013, -0.02], [0.089, 0.01, 0.0021]])   # on no cell face
    last = np.full(2, -1, dtype=np.int64)
    cells, _ = loc.locate(pos, last)
    assert np.all(last >= 0)
    stale = np.array([0, 0], dtype=np.int64)      # wrong cells, far away
    cells2, _ = loc.locate(pos, stale)
    np.testing.assert_array_equal(cells, cells2)
    np.testing.assert_array_equal(stale, last)


def test_particles_feel_the_liquids_drive_even_when_it_is_replaced():
    """The particles' pressure-gradient force ρf V_p F(t) takes F from the liquid's
    current drive: one set after the model was built reaches the particles too."""
    from solver.fluid.solver import uniform_drive
    from solver.validation.coupling import one_sphere, pipe

    model = one_sphere(pipe(), 2e-3, 2000.0, two_way=False, dt_f=1e-3, substeps=2)
    model.advance(1)
    model.liquid.drive = uniform_drive(lambda t: 5.0 + t)
    np.testing.assert_array_equal(model.coupling.particle_side.drive(0.25), [5.25, 0.0, 0.0])
