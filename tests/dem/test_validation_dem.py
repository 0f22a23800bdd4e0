"""The DEM validation cases (solver.dem.validation) at the reduced sizes.

Each case compares with its analytic answer; the tolerances are defined, and justified,
in the case itself, which is what ``segsim validate`` runs.
"""

import pytest

from solver.validation import run_case

pytestmark = pytest.mark.validation


def _check(name, **overrides):
    results = run_case(name, reduced=True, **overrides)
    assert results, f"{name} measured nothing"
    failed = [m.as_json() for m in results if not m.passed]
    assert not failed, failed
    return results


def test_restitution():
    res = _check("restitution")
    assert {m.params["pair"] for m in res} == {"particle-particle", "particle-wall"}
    assert {m.params["e"] for m in res} == {0.3, 0.6, 0.9}


def test_incline_rolls_and_slides():
    res = _check("incline")
    assert [m.params["regime"] for m in res] == ["rolling", "sliding"]


def test_energy_conserved():
    _check("energy")


def test_momentum_conserved():
    _check("momentum")


def test_packing_fraction():
    _check("packing")


@pytest.mark.mpi
def test_decomposition_1_2_4_ranks():
    res = _check("decomposition")
    assert {m.params["ranks"] for m in res} == {2, 4}
    crossing = res[-1]
    assert crossing.params["seam_crossings"] > 0 and crossing.params["face_crossings"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["energy", "decomposition", "packing"])
def test_full_size(name):
    results = run_case(name)
    assert all(m.passed for m in results), [m.as_json() for m in results]
