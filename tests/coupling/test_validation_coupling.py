"""The coupling's validation cases at reduced size (tolerances in solver.validation.coupling)."""

import pytest

from solver.validation.registry import run_case


def _check(name, reduced=True, **kw):
    ms = run_case(name, reduced=reduced, **kw)
    assert ms
    failed = [(m.params.get("quantity"), m.measured, m.expected, m.tolerance)
              for m in ms if not m.passed]
    assert not failed, failed
    return ms


def test_settling_one_way_two_way_and_added_mass():
    ms = _check("settling")
    res = sorted({m.params["re"] for m in ms})
    assert len(res) == 2 and res[0] < 2 and 30 < res[1] < 80


@pytest.mark.slow
def test_settling_full():
    ms = _check("settling", reduced=False)
    assert max(m.params["re"] for m in ms) > 250


def test_tracer_follows_the_oscillating_flow():
    _check("tracer")


def test_coupled_momentum_exchange_closes():
    _check("coupled-momentum")


@pytest.mark.mpi
def test_deposition_conserves_across_walls_seam_and_ranks():
    ms = _check("deposition")
    assert {m.params.get("ranks") for m in ms} >= {2, 4}


@pytest.mark.mpi
def test_decomposition_coupled_1_2_4_ranks():
    _check("decomposition-coupled")


def test_ergun_fixed_bed_pressure_drop():
    ms = _check("ergun")
    assert all(0.6 < m.params["porosity_core"] < 0.8 for m in ms)


@pytest.mark.slow
def test_ergun_full_range():
    ms = _check("ergun", reduced=False)
    assert min(m.params["re_p"] for m in ms) < 5 < 50 < max(m.params["re_p"] for m in ms)
