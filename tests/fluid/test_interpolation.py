"""Local cubic interpolation and semi-Lagrangian advection (unit tests, no grid package)."""

import numpy as np
import pytest

from solver.fluid.advection import advect, departure_points
from solver.fluid.interpolation import cubic_at, cubic_field


def _lattice(shape):
    return np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")


def test_cubic_reproduces_tricubic_polynomials_including_one_sided_windows():
    # A tensor-product cubic is reproduced exactly by 4-point Lagrange windows, also by the
    # windows shifted inwards at the ends; only round-off may remain (values are O(10^3)).
    shape = (7, 6, 5)
    a, b, c = _lattice(shape)
    f = np.ascontiguousarray((1 + a - 0.3 * a**3) * (2 - b**2 + 0.1 * b**3) * (c**3 - c))
    rng = np.random.default_rng(1)
    for _ in range(200):
        p = rng.uniform(0, np.array(shape) - 1)
        exact = (1 + p[0] - 0.3 * p[0]**3) * (2 - p[1]**2 + 0.1 * p[1]**3) * (p[2]**3 - p[2])
        assert cubic_at(f, *p, False) == pytest.approx(exact, abs=1e-9)


def test_cubic_interpolation_is_fourth_order():
    # Interpolating sin at cell midpoints: the 1D Lagrange error is (3/128) h^4 f'''' so
    # halving h must divide the error by ~16; accept >= 13 (observed order > 3.7).
    errs = []
    for n in (16, 32):
        h = 2 * np.pi / n
        x = np.arange(n + 4) * h
        f = np.ascontiguousarray(np.broadcast_to(np.sin(x)[:, None, None], (n + 4, 4, 4)))
        pts = 2 + np.arange(n) + 0.5
        err = max(abs(cubic_at(f, q, 1.5, 1.5, False) - np.sin(q * h)) for q in pts)
        errs.append(err)
    assert errs[0] / errs[1] > 13.0


def test_bounded_cubic_creates_no_new_extrema():
    # A step profile makes the plain cubic overshoot; the clipped one stays within the
    # values of the containing cell (Bermejo-Staniforth), so k and eps stay positive.
    f = np.zeros((8, 4, 4))
    f[4:] = 1.0
    over = cubic_at(f, 3.5, 1.0, 1.0, False)
    assert over < 0.0 or over > 1.0 or cubic_at(f, 4.5, 1.0, 1.0, False) > 1.0
    vals = [cubic_at(f, x, 1.0, 1.0, True) for x in np.linspace(1, 6, 101)]
    assert min(vals) >= 0.0 and max(vals) <= 1.0


def test_semi_lagrangian_translation_is_accurate_at_cfl_above_one():
    # Uniform axial velocity: the departure point is exact, so one step translates the
    # field by d = 1.4 cells (CFL 1.4) with only the O(h^4) interpolation error.
    n, halo = 32, 3
    h = 1.0 / n
    x = (np.arange(n + 2 * halo) - halo) * h
    f = np.ascontiguousarray(np.broadcast_to(np.sin(2 * np.pi * x)[:, None, None],
                                             (n + 2 * halo, 5, 5)))
    uc = np.zeros((3,) + f.shape)
    uc[0] = 1.4  # lattice units per second, dt = 1
    pts = np.zeros_like(uc)
    dmax = departure_points(uc, 1.0, halo, halo + n, 2, pts)
    assert dmax == pytest.approx(1.4)
    out = advect(f, pts, halo, halo + n)
    exact = np.sin(2 * np.pi * (x - 1.4 * h))
    err = np.abs(out[halo:halo + n, 2, 2] - exact[halo:halo + n]).max()
    # Lagrange bound: max|t(t-1)(t-2)(t-3)|/24 = 3/128 on the central interval, times
    # h^4 max|f''''| = (2 pi / 32)^4 -> 3.49e-5; the fractional part 0.4 is near the worst
    # point, so the bound must hold but not by much (it is a real check of the weights)
    bound = 3.0 / 128.0 * (2 * np.pi * h) ** 4
    assert err <= bound
    assert err > 0.5 * bound


def test_departure_point_of_solid_rotation_is_second_order():
    # Solid rotation U = Omega (-(k - c), j - c): the exact departure point lies on the
    # circle through the node; the midpoint rule's radial error is O(dt^3), so halving dt
    # divides it by ~8 (accept > 6).
    nj = nk = 21
    c = 10.0
    _, jj, kk = _lattice((7, nj, nk))
    uc = np.zeros((3, 7, nj, nk))
    uc[1] = -(kk - c)
    uc[2] = jj - c
    errs = []
    for dt in (0.1, 0.05):
        pts = np.zeros_like(uc)
        departure_points(uc, dt, 3, 4, 4, pts)
        j, k = 15, 10
        exact = np.array([c + 5 * np.cos(-dt), c + 5 * np.sin(-dt)])
        errs.append(np.hypot(*(pts[1:, 3, j, k] - exact)))
    assert errs[0] / errs[1] > 6.0


def test_cubic_field_matches_pointwise_kernel():
    rng = np.random.default_rng(3)
    f = rng.standard_normal((9, 6, 6))
    pts = rng.uniform(0, 5, (3, 9, 6, 6))
    out = np.zeros_like(f)
    cubic_field(f[None], pts, 2, 7, False, out[None])
    assert out[3, 2, 4] == cubic_at(f, *pts[:, 3, 2, 4], False)
    assert np.all(out[:2] == 0) and np.all(out[7:] == 0)


@pytest.mark.parametrize("bounded", [False, True])
def test_fields_interpolated_together_equal_each_alone(bounded):
    # the fields share each point's weights; the arithmetic per value is unchanged
    rng = np.random.default_rng(4)
    f = rng.standard_normal((2, 9, 6, 6))
    pts = rng.uniform(-1, 6, (3, 9, 6, 6))     # some outside: clamped alike
    both = np.zeros_like(f)
    cubic_field(f, pts, 0, 9, bounded, both)
    for q in range(2):
        alone = np.zeros_like(f[q])
        cubic_field(f[q][None], pts, 0, 9, bounded, alone[None])
        np.testing.assert_array_equal(both[q], alone)
        assert both[q, 4, 1, 5] == cubic_at(f[q], *pts[:, 4, 1, 5], bounded)
