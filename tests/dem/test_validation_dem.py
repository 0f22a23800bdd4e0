"""The DEM validation cases (solver.validation.dem) at the reduced sizes.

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
    assert {m.params["pair"] for m in res} == {"S-S", "S-wall", "S-L"}
    assert {m.params["e"] for m in res} == {0.3, 0.6, 0.9}
    assert len(res) == 3 * 3 * 2 * 2      # pairs x e x (check, default) x (e, t_c)
    default = [m for m in res if m.params["time_step"] == "default"]
    check = [m for m in res if m.params["time_step"] == "check"]
    assert len(default) == len(check) == 18
    # the default Δt is the users' t_c(S-S)/20, so S-L and S-wall contacts last a
    # non-integer number of steps; the check runs at t_c/50 of each pair with the 1% bound
    assert {m.params["pair"]: m.params["steps_per_contact"] for m in default} == {
        "S-S": 20.0, "S-L": 24.84, "S-wall": 28.28}
    assert all(m.params["steps_per_contact"] == 50.0 and m.tolerance == 0.01
               for m in check if m.params["quantity"] == "rebound/impact speed")
    for m in default:
        if m.params["quantity"] == "rebound/impact speed":
            assert m.tolerance == pytest.approx(0.01 + abs(m.params["predicted_scheme_error"]),
                                                abs=1e-5)


def test_incline_rolls_and_slides():
    res = _check("incline")
    assert [m.params["regime"] for m in res] == ["rolling", "sliding"]


def test_energy_conserved():
    res = _check("energy")
    by_step = {m.params["time_step"]: m for m in res}
    assert by_step["check"].tolerance == 1e-4 and by_step["check"].params[
        "steps_per_contact"] == 40.0
    assert by_step["default"].params["steps_per_contact"] == 20.0
    assert by_step["default"].tolerance == pytest.approx(1e-4 * 2**2.5)


def test_momentum_conserved():
    _check("momentum")


def test_packing_fraction():
    _check("packing")


@pytest.mark.mpi
def test_decomposition_1_2_4_ranks():
    res = _check("decomposition")
    by = {(m.params["ranks"], m.params["quantity"]): m for m in res[:-1]}
    for n in (2, 4):
        diff = by[(n, "max per-particle relative state difference")]
        assert diff.tolerance == 1e-9 and diff.measured <= 1e-9
        # migration happened in the compared run: grains crossed slab faces
        assert by[(n, "slab-face crossings")].measured >= 1
    for n in (1, 2, 4):
        assert by[(n, "rebuilds")].measured >= 1
        assert by[(n, "seam crossings")].measured >= 1
        # no blast: the damped bed never gains energy (the old fixture gained 180x)
        assert by[(n, "max (E - E0) / KE0")].measured <= 0.01
        assert by[(n, "max (E - E0) / KE0")].params["final (E - E0) / KE0"] < 0.0
        start, end = by[(n, "max (E - E0) / KE0")].params["largest speed at start, end (m/s)"]
        assert end < 1.5 * start
    # the same physics on every decomposition: the same rebuilds and seam crossings
    for what in ("rebuilds", "seam crossings"):
        assert len({by[(n, what)].measured for n in (1, 2, 4)}) == 1
    crossing = res[-1]
    assert crossing.params["quantity"] == "particles lost or duplicated"
    assert crossing.params["seam_crossings"] > 0 and crossing.params["face_crossings"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["energy", pytest.param("decomposition", marks=pytest.mark.mpi),
                                  "packing"])
def test_full_size(name):
    results = run_case(name)
    assert all(m.passed for m in results), [m.as_json() for m in results]
