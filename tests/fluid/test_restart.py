"""FluidSolver.state / restore: a liquid run restarted in a fresh solver is bitwise equal.

The moving-blob flow of ``solver.validation.mpi.fluid.fluid_restart`` changes the liquid
fraction every step and reuses preconditioners factorized steps before the restart, so
every hidden quantity (previous-step velocity, flux halos, counters, factorization
inputs) must be in the state. Exact equality is asserted: any difference is missing state.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.validation.mpi.fluid import fluid_restart

FIELDS = ("u", "p", "k", "eps", "flux", "time")


# jacobi_below None: the default, every diffusion solve on the FFT-mode preconditioners,
# reused between refactorizations (the state they carry); 0.5: the diagonal where it is
# enough (no state)
@pytest.mark.parametrize("turbulence, jacobi_below", [
    ("laminar", None), ("k-epsilon", None), ("k-epsilon", 0.5)])
def test_restart_is_bitwise_on_one_block(turbulence, jacobi_below):
    worst = fluid_restart(None, turbulence, jacobi_below=jacobi_below)
    assert all(worst[f] == 0.0 for f in FIELDS), worst


@pytest.mark.parametrize("turbulence, drop", [
    ("laminar", ("uc_prev",)),                        # the advection's extrapolation
    ("k-epsilon", ("diffusion_preconditioners",)),    # factorized before the restart
])
def test_the_comparison_sees_missing_state(turbulence, drop):
    worst = fluid_restart(None, turbulence, drop=drop)
    assert max(worst[f] for f in ("u", "p")) > 0.0, worst


def test_restore_rejects_a_foreign_state():
    from solver.fluid.geometry import from_periodic_grid
    from solver.fluid.solver import FluidSolver
    from solver.grid.pipe import make_pipe
    from solver.parallel.halo import PeriodicExchange

    def solver(n):
        pg = make_pipe(diameter=0.05, length=0.09, n_axial=n, n_cross=8, first_cell=None,
                       beta=1.2)
        return FluidSolver(from_periodic_grid(pg, 3), PeriodicExchange(n, 3))

    a, b = solver(8), solver(12)
    with pytest.raises(ValueError, match="shape"):
        b.restore(a.state())
    with pytest.raises(ValueError, match="lacks"):
        b.restore({"u": a.u})


@pytest.mark.mpi
@pytest.mark.parametrize("turbulence", ["laminar", "k-epsilon"])
def test_restart_is_bitwise_on_two_ranks(tmp_path, turbulence):
    from solver.parallel.launch import run_mpi

    out = tmp_path / "restart.npz"
    run_mpi(["solver.validation.mpi.fluid", str(out), "--restart", "--turbulence",
             turbulence], 2, timeout=600)
    worst = np.load(out)
    assert all(float(worst[f]) == 0.0 for f in FIELDS), dict(worst)
