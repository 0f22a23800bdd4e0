"""The implicit diffusion solve meets its tolerance on the balance rows, whatever the wall
rows hold.

The wall (Dirichlet) rows of the theta-scheme system hold the field itself, f, while the
balance rows hold Phi V f, some 10^7 times smaller on the reference grid (V ~ 1e-7 m^3).
A stopping test against ||b|| over all rows is then met by the starting guess (the advected
field, exact on the wall rows): k and epsilon of the reference case were not diffused at
all in 528 of 600 solves (t/T 0-1.5) before the test was made against the balance rows.
"""

import numpy as np

from solver.fluid.solver import FluidConfig
from solver.fluid.viscous import ImplicitDiffusion, face_average
from solver.validation.problems import pipe_grid, single_block


def _k_like_problem():
    """A k-like field (1e-3 m^2/s^2 with a 20% bump, non-zero on the wall nodes) and the
    diffusion solver of a non-uniform nu_t, on a coarse reference pipe grid."""
    s = single_block(pipe_grid(8, 12), FluidConfig(nu=1e-6), None)
    g = s.g
    x = g.x
    r2 = x[1] ** 2 + x[2] ** 2
    k = 1e-3 * (1.0 + 0.2 * np.exp(-r2 / (0.01 ** 2)) * np.cos(2 * np.pi * x[0] / 0.09))
    s.fill(k)
    # nu_t as in the reference case (1e-5 m^2/s near the axis), varying along it too
    nu_t = 1e-6 + 1e-5 * (1.0 - r2 / 0.025 ** 2).clip(0.0) * (1.5 + np.sin(2 * np.pi * x[0] / 0.09))
    mu_f = np.zeros((3,) + g.shape)
    face_average(nu_t, s.i0, s.i1, mu_f)
    solver = ImplicitDiffusion(g, s.ex, s.cg, mu_f, s.vol, 1.0, 2e-3)
    return s, solver, k


def test_balance_rows_meet_the_tolerance_when_wall_rows_dominate_b():
    s, solver, k = _k_like_problem()
    i0, i1 = s.i0, s.i1
    wall = solver.wall
    new = solver.solve(k)
    # the system's own residual on the balance rows, against their right-hand side
    full = k.copy()
    full[i0:i1] = new
    s.fill(full)
    kx = solver._matvec(np.ascontiguousarray(new).reshape(1, -1)).reshape(new.shape)
    rhs = solver.liquid_volume[i0:i1] * k[i0:i1]
    balance = ~np.broadcast_to(wall, new.shape)
    residual = np.linalg.norm((rhs - kx)[balance]) / np.linalg.norm(rhs[balance])
    # tol 1e-10 on the balance rows; 10x for the last iteration's update not yet in x
    assert residual <= 1e-9, residual
    # and the field did diffuse: dt nu_t / h^2 ~ 1e-3 on this grid, so the bump changes
    # by about 1e-3 of its amplitude in one step (the starting guess alone changes nothing)
    change = np.abs(new - k[i0:i1])[balance].max()
    assert change > 1e-4 * np.abs(k[i0:i1] - 1e-3)[balance].max(), change
    # the wall rows keep their value exactly
    np.testing.assert_array_equal(new[np.broadcast_to(wall, new.shape)],
                                  k[i0:i1][np.broadcast_to(wall, new.shape)])
