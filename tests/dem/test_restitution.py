"""Normal impacts: the rebound ratio and contact time against the analytic pair, any phase.

The `restitution` validation case samples a few impact phases; these tests sweep the phase
finely (where in a step the contact starts), which is where the dashpot's switching error
showed: before the dashpot was weighted by the part of the step a contact lasts, e = 0.3
rebounded 4.9% low at Δt = t_c/50 for an impact starting 0.975 of a step before
touching, and up to 13% low at t_c/20, while the sampled phases saw 0.2% and 1.4%.
"""

import math

import numpy as np
import pytest

from solver.dem.contact import ContactModel, damping_ratio, default_time_step, pair_tables
from solver.validation.dem import (
    L_GRAIN,
    PAIRS,
    S_GRAIN,
    analytic_contact_time,
    collision,
    effective_mass,
    scheme_rebound_ratio,
)


def test_pair_tables_match_the_analytic_pair():
    # m* = m_S m_L / (m_S + m_L) for S-L, m_S / 2 for S-S, m_S against a wall, and
    # t_c = π / √(k/m* - (η/2m*)²), computed here from the masses alone
    model = ContactModel(k_n=5000.0, restitution=0.3)
    t = pair_tables([S_GRAIN, L_GRAIN], model)
    m_s, m_l = (math.pi / 6 * 2000.0 * d**3 for d in (0.002, 0.003))
    expected = {(0, 1): m_s * m_l / (m_s + m_l), (0, 0): m_s / 2, (0, 2): m_s,
                (1, 2): m_l, (1, 1): m_l / 2}
    zeta = damping_ratio(0.3)
    for (a, b), m_eff in expected.items():
        assert t.m_eff[a, b] == pytest.approx(m_eff, rel=1e-14)
        assert t.m_eff[b, a] == pytest.approx(m_eff, rel=1e-14)
        w0 = math.sqrt(5000.0 / m_eff)
        assert t.contact_time[a, b] == pytest.approx(math.pi / (w0 * math.sqrt(1 - zeta**2)),
                                                     rel=1e-12)
        assert t.eta_n[a, b] == pytest.approx(2 * zeta * math.sqrt(m_eff * 5000.0), rel=1e-12)
    assert effective_mass("S-L") == pytest.approx(expected[(0, 1)], rel=1e-14)
    # the default Δt is set by the shortest contact, S-S: S-L contacts last 24.8 steps
    dt = default_time_step(t)
    assert dt == pytest.approx(t.contact_time[0, 0] / 20, rel=1e-14)
    assert t.contact_time[0, 1] / dt == pytest.approx(20 * math.sqrt(expected[(0, 1)] / (m_s / 2)))


@pytest.mark.parametrize("pair", list(PAIRS))
def test_rebound_at_every_phase_of_the_step(pair):
    # Δt = t_c/50 of the pair: within the case's 1% at any phase (40 phases, e = 0.3, the
    # most damped case); the S-L pair is the mixed-species one, with m* = m_S m_L/(m_S+m_L)
    phases = (np.arange(40) + 0.5) / 40
    res = np.array([collision(0.3, pair, 50, ph) for ph in phases])
    err_e = res[:, 0] / 0.3 - 1
    assert np.abs(err_e).max() < 0.01, (phases[np.argmax(np.abs(err_e))], err_e.min())
    assert np.abs(res[:, 1] - 1).max() < 0.02
    # second order: the phase changes e by far less than the 1% bound
    assert err_e.max() - err_e.min() < 0.002


@pytest.mark.parametrize("pair", ["S-L", "S-wall"])
def test_rebound_at_the_default_time_step_at_every_phase(pair):
    # the Δt users get (t_c/20 of S-S): 24.8 steps per S-L contact, 28.3 per S-wall, so
    # the impact phase is never aligned with the steps. Measured against the analytic e,
    # within 1% on top of the scheme's own predicted in-contact error.
    e = 0.3
    phases = (np.arange(40) + 0.5) / 40
    res = np.array([collision(e, pair, None, ph) for ph in phases])
    per_contact = res[0, 2]
    w0dt = math.sqrt(5000.0 / effective_mass(pair)) * analytic_contact_time(
        e, 5000.0, effective_mass(pair)) / per_contact
    bias = scheme_rebound_ratio(e, w0dt) / e - 1
    assert -0.02 < bias < -0.005            # a second-order error of ~1% at these Δt
    err = res[:, 0] / e - 1
    # (before the dashpot was weighted by the part of the step the contact lasts, S-wall
    # gave -6.7% to +1.9% over these phases)
    assert np.abs(err).max() < 0.01 + abs(bias), (err.min(), bias)
    assert np.abs(res[:, 1] - 1).max() < 0.02


@pytest.mark.parametrize("e", [0.3, 0.6, 0.9])
def test_predicted_scheme_error(e):
    # the in-contact rebound ratio of the scheme: tends to e as Δt -> 0, at second order
    # with the leading term -(11/24)|ln e| (ω0 Δt)² when the damping is light, and it is
    # what the solver measures, up to the switching term, at phase-aligned steps
    zeta = damping_ratio(e)
    errs = [scheme_rebound_ratio(e, h) / e - 1 for h in (0.1, 0.05)]
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)
    if e == 0.9:
        assert errs[1] == pytest.approx(-11 / 24 * abs(math.log(e)) * 0.05**2, rel=0.02)
    for pair in ("S-S", "S-wall"):
        w0dt = math.pi / (20 * math.sqrt(1 - zeta**2))      # Δt = t_c/20 of the pair
        measured = collision(e, pair, 20, 0.5)[0] / e - 1
        predicted = scheme_rebound_ratio(e, w0dt) / e - 1
        assert abs(measured - predicted) < w0dt**2 / 8
