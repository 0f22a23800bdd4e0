"""TFI and the cubic-spline derivative operators used by the elliptic solver."""

import numpy as np
import pytest

from solver.grid.splines import derivative
from solver.grid.tfi import beta_for_first_cell, tanh_two_sided, tfi_2d, tfi_3d


def test_tanh_distribution_first_cell_and_symmetry():
    s = tanh_two_sided(25, beta_for_first_cell(25, 0.01))
    # brentq was asked for xtol 1e-14 on β; the interval follows to ~1e-12
    assert s[1] == pytest.approx(0.01, abs=1e-10)
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-15)
    assert np.all(np.diff(s) > 0)


def test_tfi_3d_reproduces_trilinear_maps_and_faces():
    rng = np.random.default_rng(1)
    s, t, u = (np.sort(np.r_[0, rng.random(n - 2), 1]) for n in (5, 6, 7))
    A = rng.normal(size=(3, 3))
    S, T, U = np.meshgrid(s, t, u, indexing="ij")
    p = np.stack([S, T, U], -1)
    # an affine map plus a trilinear term: TFI with these blends is exact for both
    x = p @ A.T + (S * T * U)[..., None] * np.array([0.3, -0.2, 0.1])
    y = np.array(x)
    y[1:-1, 1:-1, 1:-1] = 1e9  # the interior must not be read
    np.testing.assert_allclose(tfi_3d(y, s, t, u), x, atol=1e-13)


def test_tfi_2d_matches_edges():
    s = np.linspace(0, 1, 6)
    t = np.linspace(0, 1, 4) ** 2
    th = np.linspace(0, 1, 6)
    edges = {"k0": np.c_[np.zeros(6), th, np.zeros(6)],
             "k1": np.c_[np.zeros(6), th, 1 + 0.1 * np.sin(np.pi * th)],
             "j0": np.c_[np.zeros(4), np.zeros(4), t],
             "j1": np.c_[np.zeros(4), np.ones(4), t]}
    x = tfi_2d(edges, s, t)
    np.testing.assert_allclose(x[:, 0], edges["k0"], atol=1e-15)
    np.testing.assert_allclose(x[:, -1], edges["k1"], atol=1e-15)
    np.testing.assert_allclose(x[0], edges["j0"], atol=1e-15)
    np.testing.assert_allclose(x[-1], edges["j1"], atol=1e-15)


def _cross_errors(n: int, scheme: str) -> float:
    # f = sin(a ξ) cos(b η) on a lattice of n nodes per direction, spacing h = 1/(n-1)
    # in the unit square; derivatives w.r.t. the lattice index are h² f_{ξη}.
    h = 1.0 / (n - 1)
    xi = np.linspace(0, 1, n)
    X, Y = np.meshgrid(xi, xi, indexing="ij")
    f = (np.sin(2.1 * X) * np.cos(1.7 * Y))[None, :, :]
    f = np.repeat(f, 4, axis=0)
    fx = derivative(f, 1, scheme=scheme)
    fxy = derivative(fx, 2, scheme=scheme) / h**2
    exact = -2.1 * 1.7 * np.cos(2.1 * X) * np.sin(1.7 * Y)
    # interior nodes away from the closures (the closures are third order)
    q = slice(n // 4, n - n // 4)
    return float(np.abs(fxy[0, q, q] - exact[q, q]).max())


def test_spline_cross_derivative_is_fourth_order_central_second():
    e_s = [_cross_errors(n, "spline") for n in (17, 33, 65)]
    e_c = [_cross_errors(n, "central") for n in (17, 33, 65)]
    order_s = np.log2(e_s[1] / e_s[2])
    order_c = np.log2(e_c[1] / e_c[2])
    # asymptotic orders 4 and 2; ±0.3 covers the pre-asymptotic drift of 33→65
    assert 3.7 < order_s < 4.5
    assert 1.8 < order_c < 2.2
    # the reason to use splines: at the same lattice, far smaller cross-term error
    assert e_s[1] < 0.01 * e_c[1]


def test_periodic_spline_derivative_with_shift():
    # coordinates along a periodic axis: x_i = i L/n + 0.01 sin(2π i/n), period L
    n, L = 32, 0.09
    i = np.arange(n)
    x = np.zeros((n, 4, 4, 3))
    x[..., 0] = (i * L / n + 0.01 * np.sin(2 * np.pi * i / n))[:, None, None]
    d = derivative(x, 0, periodic=True, shift=np.array([L, 0, 0]))
    exact = L / n + 0.01 * (2 * np.pi / n) * np.cos(2 * np.pi * i / n)
    # Padé truncation ≈ (kh)⁴/180 of the slope amplitude 0.01·kh (kh = 2π/32): 1.6e-8
    np.testing.assert_allclose(d[:, 0, 0, 0], exact, atol=1e-7)
    np.testing.assert_allclose(d[..., 1:], 0.0, atol=1e-15)


@pytest.mark.parametrize("scheme,degree", [("spline", 3), ("central", 2)])
def test_derivatives_exact_for_polynomials_including_line_ends(scheme, degree):
    # spline: Padé interior exact to degree 4, third-order closure exact to degree 3;
    # central with second-order one-sided ends: exact to degree 2
    rng = np.random.default_rng(2)
    c = rng.normal(size=degree + 1)
    t = np.arange(9.0)
    f = np.polynomial.polynomial.polyval(t, c)
    df = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(c))
    g = np.broadcast_to(f[None, None, :], (4, 5, 9)).copy()
    d = derivative(g, 2, scheme=scheme)
    np.testing.assert_allclose(d[0, 0], df, atol=1e-11 * np.abs(f).max())
