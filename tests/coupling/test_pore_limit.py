"""``coupling.turbulence_pore_limit``: k–ε's turbulence length scale C_μ^¾ k^{3/2}/ε is
limited to the pores' κ d_h/2 inside a bed (solver/coupling/forces.py,
solver/fluid/turbulence.py; docs/validation-bed.md)."""

import numpy as np
import pytest

from solver.coupling.forces import pore_length_scale
from solver.fluid.turbulence import KEpsilonConstants, limit_length_scale

D, KAPPA = 0.003, 0.41
C_MU = KEpsilonConstants().c_mu


def length(phi):
    out = np.empty(np.shape(phi))
    pore_length_scale(np.asarray(phi, float), D, KAPPA, out)
    return out


def test_the_pore_length_is_kappa_times_half_the_hydraulic_diameter():
    phi = np.array([0.4, 0.6, 0.7, 0.9, 0.999, 1.0])
    got = length(phi)
    # Kozeny's d_h = 4 × pore volume / grain surface = 4 Φ / (6 (1 − Φ)/d) = (2/3) d Φ/(1 − Φ)
    d_h = 4 * phi[:-1] / (6 * (1 - phi[:-1]) / D)
    np.testing.assert_allclose(got[:-1], KAPPA * d_h / 2, rtol=1e-14)
    assert got[0] == pytest.approx(2.733e-4, rel=1e-3)     # a random packing of 3 mm grains
    assert got[-1] == np.inf                                # clear liquid: no limit
    assert np.all(np.diff(got) > 0)                        # opens up with the bed


def test_eps_is_raised_only_where_the_length_scale_exceeds_the_limit():
    k = np.array([1e-2, 1e-2, 1e-4, 1e-2])
    eps = np.array([1e-3, 1.0, 1e-3, 1e-3])
    limit = np.array([1e-3, 1e-3, 1e-3, np.inf])
    before = C_MU**0.75 * k**1.5 / eps            # 0.16, 1.6e-4, 1.6e-4, 0.16 m
    out = eps.copy()
    limit_length_scale(k, out, limit, C_MU)
    after = C_MU**0.75 * k**1.5 / out
    assert after[0] == pytest.approx(1e-3, rel=1e-12)      # clipped to the limit
    np.testing.assert_array_equal(out[1:], eps[1:])       # already below it, or no limit
    assert np.all(after[:3] <= limit[:3] * (1 + 1e-12)) and before[0] > limit[0]


def test_the_bed_keeps_no_turbulence_of_its_own_and_clear_liquid_is_untouched():
    from solver.coupling.config import CouplingConfig
    from solver.coupling.sides import LiquidSide
    from tests.fluid.test_momentum_terms import _stirred_duct

    plain, limited = _stirred_duct("k-epsilon"), _stirred_duct("k-epsilon")
    LiquidSide(plain, CouplingConfig(), 1e-3, {})
    assert plain.turbulence_length_limit is None
    # grains of 0.3 mm: pores of 0.06 mm at the duct's Φ ≈ 0.6, below its start's
    # length scale (C_μ^¾ k^{3/2}/ε = 0.16 mm)
    LiquidSide(limited, CouplingConfig(turbulence_pore_diameter=0.1 * D), 1e-3, {})
    assert limited.turbulence_length_limit is not None
    i0, i1 = limited.i0, limited.i1
    inner = (slice(i0, i1), slice(2, -2), slice(2, -2))     # off the wall-function nodes
    phi = limited.liquid_fraction[inner]
    bed, clear = phi < 0.9, phi == 1.0
    assert bed.any() and clear.any()
    for s in (plain, limited):
        s.step(1e-3)
    # one step: the transport is the same in both (from the same start), the limit acts
    # after it, on the bed's nodes only
    np.testing.assert_array_equal(limited.k[inner][clear], plain.k[inner][clear])
    np.testing.assert_array_equal(limited.eps[inner][clear], plain.eps[inner][clear])
    for _ in range(19):
        for s in (plain, limited):
            s.step(1e-3)
    ell = C_MU**0.75 * limited.k[inner] ** 1.5 / limited.eps[inner]
    # every bed node within its pores' scale
    assert np.all(ell[bed] <= 0.1 * length(phi[bed]) * (1 + 1e-9))
    # and the bed's k falls below the unlimited run's: its sink grew
    assert np.median(limited.k[inner][bed] / plain.k[inner][bed]) < 0.9
