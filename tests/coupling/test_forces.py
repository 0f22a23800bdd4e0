"""The fluid force laws on a particle (solver.coupling.forces) against their published forms.

Each check is against an independent statement of the law: Stokes' drag and rotational
drag of a single sphere, Newton's drag at high Re, Ergun's packed-bed pressure drop, and
the geometry (direction, perpendicularity) of the lift forces. Tolerances are round-off
unless stated.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.coupling.forces import drag_coefficient, drag_factor, fluid_forces, gidaspow_beta

RHO, MU = 998.2, 998.2 * 1.004e-6    # water, kg/m³ and Pa s
D = 0.002


def _forces(slip, vort=(0, 0, 0), spin=(0, 0, 0), lf=1.0, d=D):
    f, t = np.zeros((1, 3)), np.zeros((1, 3))
    fluid_forces(np.array([slip], float), np.array([vort], float), np.array([spin], float),
                 np.array([lf]), np.array([d]), RHO, MU, f, t)
    return f[0], t[0]


def test_single_sphere_creeping_flow_is_stokes_drag():
    # Re = 2e-6: the Schiller-Naumann correction 0.15 Re^0.687 is 2e-5 relative
    u = 1e-6
    f, _ = _forces((u, 0, 0))
    assert f[0] == pytest.approx(3 * math.pi * MU * D * u, rel=3e-5)
    assert f[1] == f[2] == 0.0
    # and the |u_r| -> 0 limit itself is exactly Stokes
    assert drag_factor(1.0, D, RHO, MU, 0.0) == pytest.approx(3 * math.pi * MU * D, rel=1e-14)


def test_single_sphere_newton_regime():
    # Re = 1e4 > 1000: C_D = 0.44, F = C_D ρ u² π d² / 8
    u = 1e4 * MU / (RHO * D)
    f, _ = _forces((0, 0, -u))
    assert f[2] == pytest.approx(-0.44 * RHO * u * u * math.pi * D * D / 8.0, rel=1e-12)


def test_schiller_naumann_at_moderate_reynolds():
    for re in (0.1, 1.0, 100.0, 999.0):
        assert drag_coefficient(re) == pytest.approx(24 / re * (1 + 0.15 * re**0.687), rel=1e-14)


@pytest.mark.parametrize("lf", [0.4, 0.55, 0.7])
@pytest.mark.parametrize("superficial", [1e-4, 1e-2, 0.1])
def test_dense_drag_is_ergun_pressure_drop(lf, superficial):
    # Ergun: dp/dx = 150 mu (1-e)^2 U / (e^3 d^2) + 1.75 rho (1-e) U^2 / (e^3 d), U = e u_r
    # the superficial velocity; in the two-fluid balance beta u_r = e dp/dx.
    ur = superficial / lf
    ergun = (150 * MU * (1 - lf) ** 2 * superficial / (lf**3 * D**2)
             + 1.75 * RHO * (1 - lf) * superficial**2 / (lf**3 * D))
    assert gidaspow_beta(lf, D, RHO, MU, ur) * ur == pytest.approx(lf * ergun, rel=1e-13)
    # per particle: n V_p beta/(1-e) u_r with n V_p = 1 - e gives the same force density
    assert (1 - lf) * drag_factor(lf, D, RHO, MU, ur) / (math.pi / 6 * D**3) * ur == \
        pytest.approx(lf * ergun, rel=1e-13)


def test_dilute_drag_hinders_by_the_voidage_exponent():
    # Wen-Yu: at equal Re the drag per particle scales as Phi^(1 - 2.65) / ... exactly
    u = 0.05
    lf = 0.9
    re = lf * RHO * u * D / MU
    expected = math.pi / 6 * D**3 * 0.75 * drag_coefficient(re) * lf * RHO * u * lf**-2.65 / D
    assert drag_factor(lf, D, RHO, MU, u) == pytest.approx(expected, rel=1e-14)
    assert drag_factor(lf, D, RHO, MU, u) > drag_factor(1.0, D, RHO, MU, u)   # hindered


def test_saffman_lift_pushes_a_lagging_sphere_towards_the_faster_liquid():
    # shear flow u = (G z, 0, 0): omega_f = (0, G, 0); a sphere at rest at z > 0 lags
    g, z = 10.0, 0.003
    slip = (g * z, 0, 0)
    vort = (0, g, 0)
    spin = (0, 0.5 * g, 0)        # co-rotating with the liquid: no Magnus force
    f, t = _forces(slip, vort, spin)
    drag = drag_factor(1.0, D, RHO, MU, g * z) * g * z
    assert f[0] == pytest.approx(drag, rel=1e-14)
    lift = 1.615 * D * D * math.sqrt(MU * RHO / g) * (g * z) * g
    assert f[2] == pytest.approx(lift, rel=1e-14) and f[2] > 0     # up, to the faster side
    assert f[1] == 0.0
    np.testing.assert_allclose(t, 0.0, atol=1e-30)   # spinning with the liquid: no torque


def test_magnus_lift_and_rotational_drag_of_a_spinning_sphere():
    # liquid at rest, sphere moving along +x and spinning about +y: Omega = -omega
    v, w = 0.1, 50.0
    f, t = _forces((-v, 0, 0), spin=(0, w, 0))
    magnus = math.pi / 8 * D**3 * RHO * np.cross([0, -w, 0], [-v, 0, 0])
    assert f[1] == 0.0 and f[2] == pytest.approx(magnus[2], rel=1e-14)
    assert np.dot(f - [f[0], 0, 0], [-v, 0, 0]) == 0.0     # lift is across the slip
    # Stokes' rotational drag of a sphere: -8 pi mu a^3 omega = -pi mu d^3 omega
    assert t[1] == pytest.approx(-math.pi * MU * D**3 * w, rel=1e-14)
