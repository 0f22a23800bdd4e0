"""The published sediment laws (solver.validation.sediment) and the reference case's numbers.

The table of issue 21 for the reference case (U0 = 0.6 m/s, T = 0.18 s, k_s = 6 mm, the
paper's grains and water) is reproduced to the digits it gives: each value is rounded to
the table's last digit and compared exactly. The table's k_s "= 2.5 d of the mix ≈ 6 mm"
must be taken as 6.0 mm: with 2.5 × 2.5 mm = 6.25 mm the stress would be 33 Pa and θ_S 1.7.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import reference as ref
from solver.diagnostics import bed
from solver.validation import sediment as sd

pytestmark = pytest.mark.validation

U0, T, KS = 0.6, 0.18, 0.006
OMEGA = 2 * math.pi / T
D = np.array([0.002, 0.003])
RHO_S, RHO_F, G, NU = ref.GRAIN_DENSITY, ref.WATER_DENSITY, ref.GRAVITY, ref.WATER_VISCOSITY
S = RHO_S / RHO_F


def digits(x, n):
    return np.round(np.asarray(x, dtype=float), n).tolist()


# ------------------------------------------------------------------ the table
def test_the_reference_case_table():
    a = sd.orbital_amplitude(U0, T)
    assert digits(a * 1e3, 1) == 17.2                               # mm
    fw = sd.swart_friction_factor(a, KS)
    assert digits(fw, 2) == 0.18
    tau = sd.wave_shear_stress(U0, fw, RHO_F)
    assert digits(tau, 0) == 32.0                                   # Pa
    assert digits(bed.shields_number(tau, D, RHO_S, RHO_F, G), 1) == [1.6, 1.1]
    d_star = sd.dimensionless_grain_size(D, S, NU, G)
    assert digits(d_star, 0) == [43.0, 64.0]
    assert digits(sd.soulsby_whitehouse_critical_shields(d_star), 3) == [0.037, 0.044]
    assert digits(bed.mobility_number(U0, D, S, G), 0) == [18.0, 12.0]
    sleath = bed.sleath_number(U0, OMEGA, RHO_S, RHO_F, G)
    assert digits(sleath, 1) == 2.1
    assert sd.plug_flow_possible(sleath)                            # 2.1 ≫ 0.3


def test_the_table_needs_ks_of_6_mm_not_6_25():
    a = sd.orbital_amplitude(U0, T)
    tau = sd.wave_shear_stress(U0, sd.swart_friction_factor(a, 2.5 * 0.0025), RHO_F)
    assert digits(tau, 0) == 33.0
    assert digits(bed.shields_number(tau, D, RHO_S, RHO_F, G), 1) == [1.7, 1.1]


# ------------------------------------------------------------ friction factors
def test_jonsson_solves_its_own_equation():
    r = np.array([1.6, 3.0, 17.2 / 6, 50.0, 1e3, 1e5])
    fw = sd.jonsson_friction_factor(r, 1.0)
    y = 1 / (4 * np.sqrt(fw))
    np.testing.assert_allclose(y + np.log10(y), -0.08 + np.log10(r), rtol=0, atol=1e-13)


def test_both_laws_are_capped_at_0_3_and_meet_the_cap_continuously():
    assert sd.swart_friction_factor(1.0, 1.0) == 0.3
    assert sd.jonsson_friction_factor(1.57, 1.0) == 0.3
    # just above A/k_s = 1.57 both are within 0.5% of the cap (Swart 0.301, Jonsson 0.300)
    above = 1.5701
    assert sd.swart_friction_factor(above, 1.0) == pytest.approx(0.3, rel=5e-3)
    assert sd.jonsson_friction_factor(above, 1.0) == pytest.approx(0.3, rel=5e-3)


def test_friction_factor_falls_as_the_bed_gets_smoother():
    r = np.geomspace(1.6, 1e4, 50)
    for law in (sd.swart_friction_factor, sd.jonsson_friction_factor):
        assert np.all(np.diff(law(r, 1.0)) < 0)


def test_swart_agrees_with_jonsson_at_a_over_ks_about_3():
    """Swart's formula is his explicit fit of Jonsson's curve. Measured here, it departs
    from the exact solution by +2.3% at A/k_s = 3 (0.1712 against 0.1674) and by −2.0% to
    +2.6% over 1.57 < A/k_s ≤ 1000; the test allows 3%."""
    for r in (3.0, sd.orbital_amplitude(U0, T) / KS):
        sw, jo = sd.swart_friction_factor(r, 1.0), sd.jonsson_friction_factor(r, 1.0)
        assert abs(sw / jo - 1) < 0.03, (r, sw, jo)
    r = np.geomspace(1.58, 1e3, 200)
    dev = sd.swart_friction_factor(r, 1.0) / sd.jonsson_friction_factor(r, 1.0) - 1
    assert np.all(np.abs(dev) < 0.03)


# ---------------------------------------------------------------- threshold
def test_soulsby_whitehouse_limits():
    # fine grains: 0.30 (the D* → 0 limit); coarse: 0.055
    assert sd.soulsby_whitehouse_critical_shields(0.0) == pytest.approx(0.30, rel=1e-15)
    assert sd.soulsby_whitehouse_critical_shields(1e9) == pytest.approx(0.055, rel=1e-8)


def test_d_star_grows_with_the_cube_root_of_the_submerged_weight():
    d1 = sd.dimensionless_grain_size(D, S, NU, G)
    np.testing.assert_allclose(d1[1] / d1[0], 1.5, rtol=1e-15)
    # specific gravity 9 instead of 2: (s − 1) eight times larger, D* twice
    np.testing.assert_allclose(sd.dimensionless_grain_size(D, 9.0, NU, G), 2 * d1,
                               rtol=1e-14)


# ----------------------------------------------------------------- transport laws
def test_bedload_laws_have_their_published_coefficients_and_thresholds():
    assert sd.meyer_peter_muller_flux(0.047 + 1.0) == pytest.approx(8.0, rel=1e-14)
    assert sd.wong_parker_flux(0.0495 + 1.0) == pytest.approx(3.97, rel=1e-14)
    # exponent 1.5: four times the excess gives eight times the flux
    assert sd.meyer_peter_muller_flux(0.047 + 0.4) == pytest.approx(
        8 * sd.meyer_peter_muller_flux(0.047 + 0.1), rel=1e-14)
    below = np.array([0.0, 0.03, 0.047])
    assert np.all(sd.meyer_peter_muller_flux(below) == 0)
    assert np.all(sd.wong_parker_flux([0.0, 0.0495]) == 0)
    assert sd.wong_parker_flux(0.048) == 0 < sd.meyer_peter_muller_flux(0.048)


def test_the_reference_case_bedload_expectations():
    """At the table's θ (1.63 and 1.09) Wong-Parker expects q* = 7.9 (S) and 4.2 (L),
    MPM about twice that: 16.0 and 8.5."""
    theta = bed.shields_number(sd.wave_shear_stress(
        U0, sd.swart_friction_factor(sd.orbital_amplitude(U0, T), KS), RHO_F),
        D, RHO_S, RHO_F, G)
    assert digits(sd.wong_parker_flux(theta), 1) == [7.9, 4.2]
    assert digits(sd.meyer_peter_muller_flux(theta), 1) == [16.0, 8.5]


# ----------------------------------------------------------------- plug flow
def test_sleath_plug_threshold_is_the_block_coulomb_balance():
    assert sd.sleath_plug_threshold(0.4, math.atan(0.5)) == pytest.approx(0.3, rel=1e-14)
    # rises with the friction angle, falls with the porosity
    assert sd.sleath_plug_threshold(0.4, math.radians(32)) > 0.3
    assert sd.sleath_plug_threshold(0.45, math.atan(0.5)) < 0.3
    assert sd.plug_flow_possible(0.29) == np.False_
    assert sd.plug_flow_possible(0.31) == np.True_
    with pytest.raises(ValueError):
        sd.sleath_plug_threshold(1.0, 0.5)


def test_the_reference_drive_passes_the_plug_bound_from_u0_of_0_084():
    """S = U0 ω/g for ρs = 2ρf: the bound 0.3 is passed at U0 = 0.3 g/ω = 0.084 m/s,
    below every drive of the robustness table but 0.05 m/s."""
    u0 = np.array([0.05, 0.10, 0.15, 0.6])
    s = bed.sleath_number(u0, OMEGA, RHO_S, RHO_F, G)
    assert sd.plug_flow_possible(s).tolist() == [False, True, True, True]


def test_nielsen_and_soulsby_in_their_published_forms():
    """Soulsby's 1.39 (A/z0)^−0.52 with z0 = k_s/30 is the 0.237 (A/k_s)^−0.52 of his
    book's rough-bed line; Nielsen's law crosses the 0.3 cap at A/k_s = 1.46."""
    r = np.geomspace(1.0, 1e4, 40)
    np.testing.assert_allclose(sd.soulsby_friction_factor(r, 1.0), 0.237 * r**-0.52,
                               rtol=2e-3)   # 1.39 × 30^−0.52 = 0.2374
    assert sd.nielsen_friction_factor(1.45, 1.0) == 0.3
    assert 0.29 < sd.nielsen_friction_factor(1.48, 1.0) < 0.3


def test_the_four_rough_bed_laws_agree_within_a_quarter_above_a_over_ks_3():
    """Four fits to overlapping rough-bed data. Over 3 ≤ A/k_s ≤ 100 Jonsson, Nielsen and
    Soulsby stay within 25% of Swart (measured: Nielsen −23% at 100, Soulsby −19% at
    3.4); nearer the cap they part further (Soulsby −28% at 2.3, −37% at 1.6), which is
    why the wave-friction case holds the model against all four, not one."""
    r = np.geomspace(3.0, 100.0, 60)
    swart = sd.swart_friction_factor(r, 1.0)
    for law in (sd.jonsson_friction_factor, sd.nielsen_friction_factor,
                sd.soulsby_friction_factor):
        assert np.all(np.abs(law(r, 1.0) / swart - 1.0) < 0.25), law.__name__
        assert np.all(np.diff(law(r, 1.0)) < 0), law.__name__
    assert sd.soulsby_friction_factor(1.6, 1.0) / sd.swart_friction_factor(1.6, 1.0) < 0.7


def test_nielsen_grain_shields_is_half_f25_u0_squared_over_the_submerged_weight():
    """θ_2.5 by hand at U0 = 0.5 m/s, T = 0.18 s, d = 3 mm, s = 2: A = 14.32 mm,
    A/k_s = 1.910, f_2.5 = exp(5.5 × 1.910^−0.2 − 6.3) = exp(−1.466) = 0.2309,
    θ = ½ × 0.2309 × 0.25 / (9.81 × 0.003) = 0.979 (to the 3 digits of the hand sums)."""
    theta = float(sd.nielsen_grain_shields(0.5, 0.18, 0.003, 2.0, 9.81))
    assert theta == pytest.approx(0.979, rel=1e-3)
    u = sd.sheet_flow_velocity(0.18, 0.003, 2.0, 9.81)
    theta_at_u = float(sd.nielsen_grain_shields(u, 0.18, 0.003, 2.0, 9.81))
    assert theta_at_u == pytest.approx(1.0, abs=1e-9)


def test_the_reference_amplitude_is_the_sheet_flow_onset_of_its_larger_grains():
    """The shipped case's U0 is not chosen from its result: it is the amplitude at which
    the coarser species reaches Nielsen's sheet-flow θ_2.5 = 1 (docs/reference-case.md,
    "The drive amplitude"), to the 0.01 m/s it is written with."""
    from importlib import resources

    from solver.cases.schema import load_case

    spec = load_case(resources.files("solver.cases") / "oscillating_pipe.toml")
    coarse = max(spec.species, key=lambda sp: sp.diameter)
    u = sd.sheet_flow_velocity(spec.drive.period, coarse.diameter,
                               coarse.density / spec.liquid.density, ref.GRAVITY)
    assert spec.drive.u0 == pytest.approx(round(u, 2), abs=1e-12)
