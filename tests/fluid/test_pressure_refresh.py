"""The pressure preconditioner's refresh policy (``PressureConfig``, ``PressureSolver``).

The operator must follow Phi exactly; only the FFT/LU preconditioner may be older. Checked:
the drift trigger fires above its threshold and not below, measured from the Phi of the
last factorization and blind to axial motion; the iteration trigger; the fixed schedule;
the residual after skipped refreshes; bounded iterations with a stale preconditioner for
the moving low-Phi blob; and a bitwise restart across a skip and a refresh.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.fluid.pressure import PressureConfig, PressureSolver
from solver.parallel.halo import PeriodicExchange
from solver.validation.mpi.fluid import LENGTH, RADIUS, blob_solver
from solver.validation.problems import blob_liquid_fraction, pipe_grid

N_CROSS, N_AXIAL = 16, 24
DX, DZ = LENGTH / N_AXIAL, 2 * RADIUS / N_CROSS     # axial cell, mean section cell [m]


@pytest.fixture(scope="module")
def grid():
    return pipe_grid(N_CROSS, N_AXIAL)


def _pressure(grid, **cfg) -> PressureSolver:
    return PressureSolver(grid, PeriodicExchange(grid.ni, grid.halo), PressureConfig(**cfg))


def _bump(grid, yc: float = 0.005, zc: float = -0.004, sigma: float = 0.006) -> np.ndarray:
    """A prismatic bump (no axial variation), 1 at its largest node: its axial mean is
    itself, so Phi - delta * bump has drifted by exactly delta."""
    _, y, z = grid.x
    f = np.exp(-((y - yc) ** 2 + (z - zc) ** 2) / sigma**2)
    return f / f.max()


def _rhs(ps: PressureSolver) -> np.ndarray:
    return np.random.default_rng(1).standard_normal(ps.nown)


def test_drift_trigger_fires_above_the_threshold_and_not_below(grid):
    theta = 0.05
    ps = _pressure(grid, refresh_drift=theta, refresh_iterations=None)
    blob = blob_liquid_fraction(grid, 0.0, 0.0, LENGTH)
    ps.set_liquid_fraction(blob)                 # from the constructor's Phi = 1: 0.14
    assert (ps.refresh_reason, ps.n_factorizations) == ("drift", 2)
    # three cells along the axis: Phi changes by 0.4 pointwise, its axial mean (what
    # the preconditioner is built from) not at all
    moved = blob_liquid_fraction(grid, 0.0, 0.0, LENGTH, centre=(0.045 + 3 * DX, 0.0, -0.008))
    assert np.abs(moved - blob).max() > 0.3
    ps.set_liquid_fraction(moved)
    assert ps.refresh_reason is None and ps.last_drift < 1e-6
    bump = _bump(grid)
    ps.set_liquid_fraction(moved - 0.8 * theta * bump)
    assert ps.refresh_reason is None
    assert ps.last_drift == pytest.approx(0.8 * theta, rel=1e-9)
    ps.set_liquid_fraction(moved - 1.2 * theta * bump)
    assert (ps.refresh_reason, ps.n_factorizations) == ("drift", 3)
    # from the Phi of the last factorization, not from the previous call: two steps of
    # 0.6 theta each keep it once, then refresh
    ps.set_liquid_fraction(moved - 1.8 * theta * bump)
    assert ps.refresh_reason is None
    ps.set_liquid_fraction(moved - 2.4 * theta * bump)
    assert (ps.refresh_reason, ps.n_factorizations) == ("drift", 4)
    np.testing.assert_array_equal(ps.factored_liquid_fraction, moved - 2.4 * theta * bump)


@pytest.mark.parametrize("margin, triggers", [(1, True), (10, False)])
def test_iteration_trigger(grid, margin, triggers):
    ps = _pressure(grid, refresh_drift=np.inf, refresh_iterations=margin)
    b = _rhs(ps)
    streak = 1.0 - 0.6 * _bump(grid)             # prismatic: the fresh preconditioner is exact
    ps.set_liquid_fraction(streak)
    assert ps.refresh_reason is None             # no reference measured yet, no drift trigger
    ps.solve(b)                                  # with the preconditioner of Phi = 1
    ps.set_liquid_fraction(streak)
    assert ps.refresh_reason == "unmeasured"     # a reference for the iteration trigger
    assert ps.solve(b)[1].iterations == 1
    shifted = 1.0 - 0.6 * _bump(grid, yc=0.005 + DZ)
    ps.set_liquid_fraction(shifted)
    assert ps.refresh_reason is None
    stale = ps.solve(b)[1].iterations
    assert stale > 1 + 1                         # the shift costs iterations (measured: 5)
    n = ps.n_factorizations
    ps.set_liquid_fraction(shifted)
    assert (ps.refresh_reason == "iterations") is triggers
    assert ps.n_factorizations == n + triggers
    if triggers:
        assert ps.solve(b)[1].iterations == 1


def test_fixed_schedule_is_kept(grid):
    ps = _pressure(grid, refactor_every=3)
    blob = blob_liquid_fraction(grid, 0.0, 0.0, LENGTH)
    reasons = []
    for k in range(6):                            # calls 1..6 after the constructor's 0
        ps.set_liquid_fraction(blob - 0.01 * k * _bump(grid))
        reasons.append(ps.refresh_reason)
    assert reasons == [None, None, "schedule", None, None, "schedule"]
    assert ps.n_factorizations == 3


@pytest.mark.parametrize("bad", [{"refactor_every": -1}, {"refresh_drift": -0.1},
                                 {"refresh_drift": np.nan}, {"refresh_iterations": -1}])
def test_config_rejects_bad_settings(bad):
    with pytest.raises(ValueError):
        PressureConfig(**bad)


def _blob_flow(grid, cfg: PressureConfig):
    """The blob check flow (laminar) at t = 0 and its fixed step [s]."""
    s = blob_solver(grid, PeriodicExchange(grid.ni, grid.halo), "laminar", cfg)
    return s, 0.5 * s.stable_dt()


def _advance(s, dt: float, steps: int, cells: float = 0.5, rise: bool = True):
    """Step ``s``, the blob moving ``cells`` per step along the axis and, if ``rise``,
    as many section cells upwards; yields each step's StepInfo."""
    v, w = cells * DX / dt, (cells * DZ / dt if rise else 0.0)
    for _ in range(steps):
        t = s.t + dt
        phi = blob_liquid_fraction(s.g, t, v, LENGTH, centre=(0.045, 0.0, -0.008 + w * t))
        yield s.step(dt, liquid_fraction_new=phi)


def _blob_run(grid, cfg: PressureConfig, steps: int, rise: bool = True):
    """(solver, StepInfo) after each of ``steps`` steps of the moving blob."""
    s, dt = _blob_flow(grid, cfg)
    for info in _advance(s, dt, steps, rise=rise):
        yield s, info


@pytest.mark.parametrize("rise", [False, True])
def test_operator_exact_and_residual_met_after_skipped_refreshes(grid, rise):
    skipped = 0
    for s, info in _blob_run(grid, PressureConfig(), 10, rise=rise):
        skipped += s.pressure.refresh_reason is None
        assert info.pressure_residual <= 1e-8
        if not rise:   # only the axial motion keeps the discrete liquid volume
            assert info.continuity_residual <= 1e-8
    assert skipped >= 6
    # the operator is the one of the current Phi, whatever the preconditioner's age
    assert not np.array_equal(s.pressure.factored_liquid_fraction, s.liquid_fraction)
    fresh = _pressure(grid, refactor_every=1)
    fresh.set_liquid_fraction(s.liquid_fraction)
    assert abs(fresh.A - s.pressure.A).max() == 0.0


def test_stale_preconditioner_iterations_stay_bounded_for_the_moving_blob(grid):
    # Never refreshed, the preconditioner stays the one of Phi = 1, the stalest there
    # is for the blob (its whole depth is drift), while the blob moves 6 cells along
    # the axis and 6 section cells upwards. Measured: 7-8 iterations against 7.
    every = [i.pressure_iterations
             for _, i in _blob_run(grid, PressureConfig(refactor_every=1), 12)]
    never = [i.pressure_iterations
             for _, i in _blob_run(grid, PressureConfig(refactor_every=0), 12)]
    policy = [i.pressure_iterations for _, i in _blob_run(grid, PressureConfig(), 12)]
    assert max(never) <= max(every) + 2
    assert max(policy) <= max(every) + 1
    assert np.mean(policy) <= np.mean(every) + 1.0


RESTART_CASES = {
    # refreshes (measured): by drift at steps 5 and 10; for a reference at step 2, by
    # iterations at 6 and 11
    "drift": PressureConfig(refresh_drift=0.1, refresh_iterations=None),
    "iterations": PressureConfig(refresh_drift=np.inf, refresh_iterations=0),
}


def _restart(grid, cfg: PressureConfig, n1: int, n2: int, tamper=None):
    """Straight n1 + n2 steps against the state at n1 restored and run n2 steps.

    Returns both solvers, the refresh reasons of every straight step and of the
    restored steps, and whether the state at n1 held a preconditioner older than Phi.
    """
    a, dt = _blob_flow(grid, cfg)
    reasons = []
    for k, _ in enumerate(_advance(a, dt, n1 + n2), 1):
        reasons.append(a.pressure.refresh_reason)
        if k == n1:
            state = a.state()
            stale = not np.array_equal(a.pressure.factored_liquid_fraction,
                                       a.liquid_fraction)
    b, _ = _blob_flow(grid, cfg)
    if tamper is not None:
        state["pressure"] = {**state["pressure"], **tamper}
    b.restore(state)
    restored = [b.pressure.refresh_reason for _ in _advance(b, dt, n2)]
    return a, b, reasons, restored, stale


@pytest.mark.parametrize("trigger", sorted(RESTART_CASES))
def test_restart_across_a_skip_and_a_refresh_is_bitwise(grid, trigger):
    n1, n2 = 3, 5
    a, b, reasons, restored, stale = _restart(grid, RESTART_CASES[trigger], n1, n2)
    after = reasons[n1:]
    # the restart lands on a preconditioner older than Phi, the run after it skips and
    # then refreshes
    assert stale
    assert after[0] is None and trigger in after, reasons
    assert restored == after
    assert b.pressure.n_factorizations == a.pressure.n_factorizations
    assert b.t == a.t
    for name in ("u", "p", "flux"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_the_restart_comparison_sees_lost_policy_state(grid):
    # without the reference iterations the restored solver refreshes for a reference
    # the straight run did not need, and the fields differ
    a, b, reasons, restored, _ = _restart(grid, RESTART_CASES["iterations"], 3, 5,
                                          tamper={"reference_iterations": -1})
    assert restored != reasons[3:]
    assert np.abs(a.p - b.p).max() > 0.0
