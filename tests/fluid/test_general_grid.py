"""The fluid on a non-prismatic grid: the grid package's periodic constricted pipe.

There the metrics vary along the axis, so the FFT-mode preconditioner (built from axially
averaged coefficients) is no longer exact; the Krylov solver must still reach its
tolerance with a mesh-independent iteration count, and the discrete continuity and
free-stream preservation must hold as on the straight pipe.
"""

import numpy as np
import pytest

from solver.fluid.geometry import from_periodic_grid
from solver.fluid.operators import divergence, face_flux
from solver.fluid.solver import FluidConfig, FluidSolver, uniform_drive
from solver.parallel.halo import PeriodicExchange


def _run(n_cross, n_axial):
    from solver.grid.shapes import make_constriction

    g = from_periodic_grid(make_constriction(depth=0.2, n_axial=n_axial, n_cross=n_cross), 3)
    u = np.zeros((3,) + g.shape)
    u[0], u[1], u[2] = 1.0, 0.3, -0.2
    f = np.zeros_like(u)
    face_flux(u, g.s_x, np.ones(g.shape), g.wj, g.wk, 3, 3 + g.ni, f)
    d = np.zeros(g.shape)
    divergence(f, 3, 3 + g.ni, d)
    gcl = np.abs(d[3:-3, 1:-1, 1:-1]).max() / np.abs(f).max()
    s = FluidSolver(g, PeriodicExchange(g.ni, 3), FluidConfig(nu=1e-4),
                    uniform_drive(lambda t: 6.4e-3))
    infos = [s.step(0.5) for _ in range(6)]
    planes = s.flux[0, 3:3 + g.ni].sum(axis=(1, 2))
    return gcl, infos, float(np.ptp(planes) / np.abs(planes).mean())


@pytest.fixture(scope="module")
def runs():
    return _run(8, 16), _run(16, 32)


def test_free_stream_preserved_on_constriction(runs):
    for gcl, _, _ in runs:
        assert gcl < 1e-13


def test_pressure_iterations_flat_and_continuity_on_constriction(runs):
    (_, coarse, spread_c), (_, fine, spread_f) = runs
    it_c = max(i.pressure_iterations for i in coarse)
    it_f = max(i.pressure_iterations for i in fine)
    assert it_f <= it_c + 2 and it_c <= 15
    for infos in (coarse, fine):
        assert all(i.pressure_residual <= 1e-8 for i in infos)
        assert all(i.continuity_residual < 1e-8 for i in infos)
    # the same volume flux through every axial plane (incompressible, closed walls),
    # to the 1e-8 solver tolerance relative to the plane flux
    assert spread_c < 1e-8 and spread_f < 1e-8
