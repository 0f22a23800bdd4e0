"""Point location details, DEM wall quads, the constricted duct and XDMF output."""

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from solver.grid.blocks import split_axial
from solver.grid.interface import FaceInterpolator, conservative_scale, face_integral
from solver.grid.locate import (
    flat_cells,
    interpolate_cubic,
    interpolate_trilinear,
    locate,
    scatter_trilinear,
)
from solver.grid.pipe import make_pipe
from solver.grid.shapes import constriction_radius, make_constriction
from solver.grid.walls import periodic_extent, wall_quads
from solver.grid.xdmf import write_grid

R = 0.025


@pytest.fixture(scope="module")
def pipe():
    return make_pipe(n_cross=8, n_axial=12, beta=0.9)


def test_warm_start_matches_cold_start(pipe):
    rng = np.random.default_rng(5)
    n = 2000
    r = 0.95 * R * np.sqrt(rng.random(n))
    th = 2 * np.pi * rng.random(n)
    p = np.c_[rng.uniform(0, pipe.length, n), r * np.cos(th), r * np.sin(th)]
    c0, xi0, s0 = locate(pipe.nodes, p, period=pipe.length)
    assert np.all(s0 == 0)
    # move every point a little, across the seam for some (x near 0 → negative x)
    q = p + rng.normal(scale=1e-3, size=p.shape) * [1, 0.3, 0.3]
    prev = flat_cells(c0, 9, 9)
    cw, xw, sw = locate(pipe.nodes, q, prev, period=pipe.length)
    cc, xc, sc = locate(pipe.nodes, q, period=pipe.length)
    ok = (sw == 0) & (sc == 0)
    assert ok.mean() > 0.99
    np.testing.assert_array_equal(cw[ok], cc[ok])
    np.testing.assert_allclose(xw[ok], xc[ok], atol=1e-9)


def test_outside_points_flagged(pipe):
    p = np.array([[0.01, 0.0, 1.2 * R], [0.01, -1.01 * R, 0.0], [0.05, 0.0, 0.0]])
    _, _, st = locate(pipe.nodes, p, period=pipe.length)
    np.testing.assert_array_equal(st, [-1, -1, 0])
    # a block (not periodic): a point beyond its axial end is outside
    b = split_axial(pipe, 4)[1]
    _, _, st = locate(b.nodes, np.array([[0.0, 0, 0], [0.03, 0, 0]]), period=0.0)
    np.testing.assert_array_equal(st, [-1, 0])


def test_cubic_interpolation_converges_fourth_order_in_xi():
    # a field that is a smooth function of the computational coordinates
    errs = []
    for n in (8, 16):
        g = make_pipe(n_cross=n, n_axial=2 * n, beta=0.9)
        ni, nj, nk, _ = g.nodes.shape
        I, J, K = np.meshgrid(np.arange(ni) / (ni - 1), np.arange(nj) / (nj - 1),
                              np.arange(nk) / (nk - 1), indexing="ij")
        f = (np.sin(2 * np.pi * I) * np.cos(2 * J) * np.exp(K))[..., None]
        rng = np.random.default_rng(1)
        m = 500
        cells = np.c_[rng.integers(0, ni - 1, m), rng.integers(0, nj - 1, m),
                      rng.integers(0, nk - 1, m)]
        xi = rng.random((m, 3))
        out = np.empty((m, 1))
        interpolate_cubic(np.ascontiguousarray(f), cells, xi, True, out)
        t = (cells + xi) / [ni - 1, nj - 1, nk - 1]
        exact = np.sin(2 * np.pi * t[:, 0]) * np.cos(2 * t[:, 1]) * np.exp(t[:, 2])
        errs.append(np.abs(out[:, 0] - exact).max())
        lin = np.empty((m, 1))
        interpolate_trilinear(np.ascontiguousarray(f), cells, xi, lin)
        assert errs[-1] < np.abs(lin[:, 0] - exact).max()
    assert np.log2(errs[0] / errs[1]) > 3.5


def test_wall_quads_cover_the_wall_and_face_the_fluid(pipe):
    v, q = wall_quads(pipe)
    n = 8
    assert v.shape == (13 * 4 * n, 3) and q.shape == (12 * 4 * n, 4)
    assert len(np.unique(v.round(12), axis=0)) == len(v)        # each vertex once
    np.testing.assert_allclose(np.hypot(v[:, 1], v[:, 2]), R, rtol=1e-13)
    a, b, c, d = (v[q[:, t]] for t in range(4))
    normal = np.cross(b - a, d - a)
    centre = (a + b + c + d) / 4
    inward = -centre * [0, 1, 1]
    assert np.all(np.einsum("ij,ij->i", normal, inward) > 0)
    # every interior edge is shared by exactly two quads (closed tube, open ends)
    edges = np.sort(np.stack([q, np.roll(q, -1, axis=1)], -1).reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert set(counts) == {1, 2} and (counts == 1).sum() == 2 * 4 * n
    # the wall area: polygon perimeter × L, below 2πRL by the chord deficit
    area = 0.5 * (np.linalg.norm(normal, axis=1)
                  + np.linalg.norm(np.cross(d - c, b - c), axis=1)).sum()
    assert 0.97 < area / (2 * np.pi * R * pipe.length) < 1.0
    assert periodic_extent(pipe) == (0.0, pipe.length)


def test_constriction_wall_and_positive_jacobian():
    g = make_constriction(depth=0.2, n_cross=10, n_axial=12, beta=0.9)
    v, _ = wall_quads(g)
    np.testing.assert_allclose(np.hypot(v[:, 1], v[:, 2]),
                               constriction_radius(v[:, 0], R, g.length, 0.2), rtol=1e-13)
    from solver.grid.metrics import cell_volumes
    assert cell_volumes(g.nodes).min() > 0
    assert g.info["residual"][-1] / g.info["residual"][0] <= 1e-8
    # x = a ξ¹ solves the x-equation exactly (φ₁ = 0), so sections stay planar, but the
    # y, z equations couple through g^{12}, g^{13} of the inclined wall: the result is
    # not the straight pipe's section scaled by R(x)
    p = make_pipe(n_cross=10, n_axial=12, beta=0.9).nodes
    scale = (constriction_radius(p[:, 0, 0, 0], R, g.length, 0.2) / R)[:, None, None, None]
    diff = np.abs(g.nodes[..., 1:] - p[..., 1:] * scale).max()
    assert diff > 1e-5, diff


def test_conservative_scale_balances_face_fluxes():
    d = make_pipe(n_cross=8, n_axial=1, beta=0.9).nodes[0]
    r = make_pipe(n_cross=13, n_axial=1, beta=0.9).nodes[0]
    fi = FaceInterpolator(d, r)
    q_d = 1.0 + 50 * d[..., 1]
    q_r = fi(q_d)
    s = conservative_scale(d, q_d, r, q_r)
    assert abs(s - 1) < 0.02                      # area mismatch of two polygons
    assert face_integral(r, s * q_r) == pytest.approx(face_integral(d, q_d), rel=1e-14)


def test_xdmf_file_describes_the_hdf5_data(tmp_path, pipe):
    blocks = split_axial(pipe, 2)
    fields = [{"p": b.nodes[..., 0] * 2, "u": b.nodes * 3} for b in blocks]
    xmf = write_grid(tmp_path / "pipe", [b.nodes for b in blocks], fields)
    root = ET.parse(xmf).getroot()
    grids = root.findall("./Domain/Grid/Grid")
    assert len(grids) == 2
    with h5py.File(tmp_path / "pipe.h5") as h5:
        for b, g in zip(blocks, grids, strict=True):
            topo = g.find("Topology")
            assert topo.get("TopologyType") == "3DSMesh"
            assert tuple(map(int, topo.get("Dimensions").split())) == b.shape
            for item in g.iter("DataItem"):
                fname, dset = item.text.strip().split(":")
                assert fname == "pipe.h5"
                dims = tuple(map(int, item.get("Dimensions").split()))
                assert h5[dset].shape == dims
            np.testing.assert_array_equal(h5[f"block_{b.index}/XYZ"][...], b.nodes)
            np.testing.assert_array_equal(h5[f"block_{b.index}/u"][...], 3 * b.nodes)


def test_location_near_the_degenerate_corner_cells_of_the_default_grid():
    # the default section has ~40 µm, nearly flat cells at the four corner points, where
    # a walk could stall or exit wrongly; compare with brute force there
    from solver.grid.locate import brute_force_cells

    g = make_pipe(n_axial=4)
    rng = np.random.default_rng(1)
    n = 20000
    th = (np.pi / 4 + np.pi / 2 * rng.integers(0, 4, n) + rng.normal(scale=0.03, size=n))
    r = R - np.abs(rng.normal(scale=1e-3, size=n))
    p = np.c_[rng.uniform(0, g.length, n), r * np.cos(th), r * np.sin(th)]
    c, xi, st = locate(g.nodes, p, period=g.length)
    ref = brute_force_cells(g.nodes, p)
    assert not np.any(st == -2)
    np.testing.assert_array_equal(st == 0, ref[:, 0] >= 0)
    on_face = np.any((xi < 1e-9) | (xi > 1 - 1e-9), axis=1)
    ok = (st == 0) & ~on_face
    np.testing.assert_array_equal(c[ok], ref[ok])
    assert ok.sum() > 0.95 * n


def test_scatter_is_the_transpose_of_the_trilinear_interpolation():
    """<scatter(v), f>_nodes = <v, interpolate(f)>_points for random fields, points and
    values (to round-off): what coupling.implicit_drag needs for the liquid to lose exactly
    the drag the grains gain; and each point's weights sum to one."""
    rng = np.random.default_rng(3)
    field = rng.standard_normal((6, 5, 7, 2))
    n = 50
    cells = np.stack([rng.integers(0, 5, n), rng.integers(0, 4, n), rng.integers(0, 6, n)],
                     axis=1).astype(np.int64)
    xi = rng.random((n, 3))
    values = rng.standard_normal((n, 2))
    at_points = np.empty((n, 2))
    interpolate_trilinear(np.ascontiguousarray(field), cells, xi, at_points)
    scattered = np.zeros_like(field)
    scatter_trilinear(values, cells, xi, scattered)
    assert np.sum(scattered * field) == pytest.approx(np.sum(values * at_points), rel=1e-12)
    ones = np.zeros((6, 5, 7, 1))
    scatter_trilinear(np.ones((n, 1)), cells, xi, ones)
    assert ones.sum() == pytest.approx(n, rel=1e-13)
