"""Elliptic (TTM) generation of the pipe grid."""

import numpy as np
import pytest

from solver.grid.elliptic import control_from_distribution, solve_elliptic
from solver.grid.metrics import cell_volumes, compute_metrics
from solver.grid.pipe import make_pipe, pipe_control, section_distribution, section_tfi
from solver.grid.tfi import tanh_two_sided

R = 0.025


@pytest.fixture(scope="module")
def pipe24():
    return make_pipe(n_cross=24, n_axial=6)


def wall_angles(sec: np.ndarray) -> np.ndarray:
    """Deviation from 90° (deg) of the k-lines leaving wall k = 0, nodes j = 1 … n−1.

    Tangent: central difference along the wall; grid line: second-order one-sided
    difference into the domain."""
    t = sec[2:, 0] - sec[:-2, 0]
    d = -1.5 * sec[1:-1, 0] + 2 * sec[1:-1, 1] - 0.5 * sec[1:-1, 2]
    c = np.einsum("ja,ja->j", t, d) / np.linalg.norm(t, axis=1) / np.linalg.norm(d, axis=1)
    return np.degrees(np.arcsin(np.abs(c)))


def test_product_grid_is_a_fixed_point():
    # x = s(j), y = s(k) stretched box: with φ from the distribution the discrete
    # system holds exactly, so the residual starts at round-off.
    s = tanh_two_sided(12, 1.5)
    x = np.zeros((4, 12, 12, 3))
    x[..., 0] = np.arange(4)[:, None, None] * 0.1
    x[..., 1] = s[None, :, None]
    x[..., 2] = s[None, None, :]
    phi = np.zeros_like(x)
    phi[..., 1] = control_from_distribution(s)[None, :, None]
    phi[..., 2] = control_from_distribution(s)[None, None, :]
    r = solve_elliptic(x, phi, periodic=True, period=np.array([0.4, 0, 0]), max_iter=0)
    assert r.residual[0] < 1e-15


@pytest.fixture(scope="module")
def default_section():
    return make_pipe(n_axial=1)


def test_elliptic_converges_and_removes_tfi_kinks(default_section):
    res = default_section.info["residual"]
    assert res[-1] / res[0] <= 1e-8           # issue: residual drop >= 1e-8
    tfi_angles = wall_angles(section_tfi(section_distribution(32), R))
    assert tfi_angles.max() > 60.0           # the start really was non-orthogonal


def test_first_cell_height_is_the_parameter(default_section):
    x = default_section.nodes[0]
    # wall-normal first cell at the four mid-side nodes; the calibration uses the
    # continuous conformal stretch, the discrete grid and tanh curvature leave ~2 %
    mid = [x[16, 1] - x[16, 0], x[16, -2] - x[16, -1], x[1, 16] - x[0, 16],
           x[-2, 16] - x[-1, 16]]
    h = np.linalg.norm(mid, axis=1)
    np.testing.assert_allclose(h, 1e-3, rtol=0.05)


def test_default_grid_orthogonality_and_volume(default_section):
    a = wall_angles(default_section.nodes[0])
    # corner points excluded (not in `a`); measured 0.51° max (at the corner
    # neighbours), so 5° is far from marginal
    assert a.max() < 5.0
    exact = np.pi * R**2 * 0.09
    # issue: within 0.2 % at the default resolution
    assert abs(cell_volumes(default_section.nodes).sum() / exact - 1) < 2e-3


def test_wall_nodes_on_circle_and_jacobian_positive(pipe24):
    x = pipe24.nodes
    for wall in (x[:, 0], x[:, -1], x[:, :, 0], x[:, :, -1]):
        r = np.hypot(wall[..., 1], wall[..., 2])
        np.testing.assert_allclose(r, R, rtol=1e-14)
    m = compute_metrics(pipe24.extended(2), halo=2)
    assert m.jacobian.min() > 0.0
    assert cell_volumes(pipe24.nodes).min() > 0.0


def test_prism_reduction_equals_full_3d_solve():
    # make_pipe solves on 4 planes and extrudes; the full periodic 3D solve must agree
    n, L = 10, 0.09
    s = section_distribution(n, beta=0.9)
    sec = section_tfi(s, R)
    start = np.repeat(sec[None], 10, axis=0)
    start[..., 0] = (L * np.arange(10) / 10)[:, None, None]
    full = solve_elliptic(start, pipe_control(s, 10), periodic=True,
                          period=np.array([L, 0, 0]), tol=1e-12)
    red = make_pipe(n_cross=n, n_axial=10, beta=0.9, tol=1e-12)
    assert full.converged
    # identical iterates up to round-off of the summation order
    np.testing.assert_allclose(full.nodes, red.nodes[:-1], atol=1e-14, rtol=0)


def test_volume_converges_at_second_order():
    exact = np.pi * R**2 * 0.09
    beta = 0.9
    err = [abs(cell_volumes(make_pipe(n_cross=n, n_axial=1, beta=beta).nodes).sum()
               / exact - 1) for n in (8, 16, 32)]
    orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    # polygonal wall: area deficit ∝ Σ Δθ³ ∝ n⁻² at fixed stretching
    assert np.all((orders > 1.8) & (orders < 2.2)), orders
