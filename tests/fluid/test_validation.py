"""The fluid validation cases at reduced size (same physics and tolerances as full size).

Each case compares against an analytic solution or a correlation; the tolerances are set
in solver/validation/fluid.py, with the reasoning in the case docstrings.
"""

import pytest

from solver.validation import run_case

pytestmark = pytest.mark.validation


def _check(name):
    ms = run_case(name, reduced=True)
    failed = [(m.name, m.measured, m.expected, m.tolerance, m.params) for m in ms
              if not m.passed]
    assert ms and not failed, failed


@pytest.mark.mpi  # its non-matching part runs on 2 MPI ranks
def test_poiseuille():
    _check("poiseuille")


def test_womersley():
    _check("womersley")


def test_continuity():
    _check("continuity")


def test_turbulent_pipe():
    _check("turbulent-pipe")


def test_volume_budget_closes_on_the_solver_fluxes_and_sees_one_wrong_face():
    """The continuity case's liquid-volume budget reads only the face fluxes, so it closes
    on the solver's F^{n+1} and fails when any one face flux (axial, j or k) is off."""
    from solver.validation.fluid import blob_flow, volume_budget

    s, dt, liquid_fraction_at = blob_flow(8, 16, 0.02, 0.01)
    liquid_fraction_old = s.liquid_fraction.copy()
    liquid_fraction_new = liquid_fraction_at(dt)
    s.step(dt, liquid_fraction_new=liquid_fraction_new)
    dvol = (liquid_fraction_new - liquid_fraction_old) * s.vol
    err, scale = volume_budget(s.flux, dvol, dt, s.i0, s.i1)
    assert scale > 0 and err / scale < 1e-8, err / scale
    # one face of each direction, off by 1e-6 of the largest slab volume change per step
    for face in ((0, s.i0 + 2, 4, 3), (1, s.i0 + 5, 2, 4), (2, s.i0 + 7, 4, 6)):
        flux = s.flux.copy()
        assert flux[face] != 0.0
        flux[face] += 1e-6 * scale / dt
        bad, _ = volume_budget(flux, dvol, dt, s.i0, s.i1)
        assert bad / scale > 5e-7, (face, bad / scale)
    # a wrong prescribed liquid-fraction change is seen too
    bad, _ = volume_budget(s.flux, 1.001 * dvol, dt, s.i0, s.i1)
    assert bad / scale > 1e-4
