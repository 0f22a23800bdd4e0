"""Metrics (GCL), the discrete divergence, and the axial block decomposition."""

import numpy as np
import pytest

from solver.grid.blocks import connectivity_table, exchange_halos, halo_nodes, split_axial
from solver.grid.metrics import compute_metrics, divergence
from solver.grid.pipe import make_pipe


@pytest.fixture(scope="module")
def pipe():
    return make_pipe(n_cross=12, n_axial=8, beta=0.9)


def normalised_divergence(m, u):
    """|div u| relative to the flux differences it cancels (dimensionless).

    Corner cells of the square-to-disk section are ~10³ times smaller than the others,
    so the raw divergence of a round-off-exact scheme scales with 1/h_min there; the
    ratio to Σ_m |flux_m| / J, the size of the summed terms, is what round-off bounds."""
    flux = np.einsum("...ma,...a->...m", m.j_dxi_dx, u)
    scale = np.abs(flux).sum(axis=-1) / m.jacobian
    return np.abs(divergence(m, u)) / scale


def test_metrics_exact_for_affine_map():
    rng = np.random.default_rng(3)
    A = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    idx = np.stack(np.meshgrid(*(np.arange(n) for n in (5, 6, 7)), indexing="ij"), -1)
    x = idx @ A.T + np.array([1.0, -2.0, 0.5])
    m = compute_metrics(x)
    np.testing.assert_allclose(m.jacobian, np.linalg.det(A), rtol=1e-12)
    np.testing.assert_allclose(m.dx_dxi, np.broadcast_to(A, m.dx_dxi.shape), atol=1e-12)
    inv = np.linalg.inv(A)
    np.testing.assert_allclose(m.dxi_dx, np.broadcast_to(inv, m.dxi_dx.shape), atol=1e-12)
    np.testing.assert_allclose(m.j_dxi_dx, np.linalg.det(A) * m.dxi_dx, atol=1e-12)
    np.testing.assert_allclose(m.g_contra, np.broadcast_to(inv @ inv.T, m.g_contra.shape),
                               atol=1e-12)


def test_cylinder_metrics_converge_second_order():
    # polar-like lattice x = ξ h, y = (1 + 0.1 η h) cos(ζ h), z = … sin: J analytic
    errs = []
    for n in (9, 17, 33):
        h = 1.0 / (n - 1)
        i, j, k = np.meshgrid(*(np.arange(n),) * 3, indexing="ij")
        r = 1 + 0.5 * j * h
        th = k * h
        x = np.stack([i * h, r * np.cos(th), r * np.sin(th)], -1)
        m = compute_metrics(x)
        exact = 0.5 * r * h**3
        q = (slice(1, -1),) * 3           # interior: central differences
        errs.append(np.abs(m.jacobian[q] / exact[q] - 1).max())
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert np.all(orders > 1.9), orders


def test_free_stream_preserved_to_round_off(pipe):
    m = compute_metrics(pipe.extended(2), halo=2)
    u = np.broadcast_to(np.array([1.0, 0.3, -0.7]), m.jacobian.shape + (3,))
    # 1e-12 relative: round-off of a handful of terms in double precision is ~1e-15
    assert normalised_divergence(m, u).max() < 1e-12
    # and a randomly perturbed lattice: the GCL is an algebraic identity of the
    # commuting D_m, it holds for any node positions (J's sign plays no part)
    rng = np.random.default_rng(0)
    x = pipe.nodes + 2e-4 * rng.normal(size=pipe.nodes.shape)
    m2 = compute_metrics(x)
    assert normalised_divergence(m2, np.ones(x.shape)).max() < 1e-12


def test_divergence_second_order_for_linear_field():
    # u = (0, y, z), div u = 2. Away from the walls the lattice is smooth and the
    # central scheme is second order; near the corner-derived lines the section map is
    # singular and the error does not converge (documented in docs/grid.md).
    errs = []
    for n in (6, 12, 24):
        g = make_pipe(n_cross=n, n_axial=4, beta=0.9)
        x = g.extended(2)
        m = compute_metrics(x, halo=2)
        u = np.zeros_like(x)
        u[..., 1:] = x[..., 1:]
        d = divergence(m, u)
        q = slice(n // 4, n - n // 4)
        errs.append(np.abs(d[m.owned, q, q] - 2.0).max())
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert orders[-1] > 1.8, (errs, orders)


def test_split_connectivity_and_halos(pipe):
    blocks = split_axial(pipe, 4)
    assert [b.n_cells for b in blocks] == [2, 2, 2, 2]
    np.testing.assert_array_equal(connectivity_table(blocks), [[3, 1], [0, 2], [1, 3],
                                                               [2, 0]])
    ext = pipe.extended(2)
    for b in blocks:
        h = halo_nodes(blocks, b.index, 2)
        start = b.i_start
        np.testing.assert_array_equal(h, ext[start: start + b.n_cells + 5])
    with pytest.raises(ValueError):
        split_axial(pipe, 3)
    with pytest.raises(ValueError):
        halo_nodes(blocks, 0, 3)


def test_block_metrics_equal_global_metrics(pipe):
    glob = compute_metrics(pipe.extended(2), halo=2)
    blocks = split_axial(pipe, 4)
    for b in blocks:
        mb = compute_metrics(halo_nodes(blocks, b.index, 2), halo=2)
        s = slice(2 + b.i_start, 2 + b.i_start + b.n_cells + 1)
        np.testing.assert_allclose(mb.j_dxi_dx[mb.owned], glob.j_dxi_dx[s],
                                   rtol=0, atol=1e-13 * np.abs(glob.j_dxi_dx).max())
        np.testing.assert_allclose(mb.jacobian[mb.owned], glob.jacobian[s], rtol=1e-12)


def test_exchange_halos_matches_periodic_field(pipe):
    blocks = split_axial(pipe, 4)
    ext = pipe.extended(2)
    # a periodic field of x
    f_ext = np.sin(2 * np.pi * ext[..., 0] / pipe.length) + ext[..., 2]
    fields = [f_ext[2 + b.i_start: 2 + b.i_start + b.n_cells + 1] for b in blocks]
    out = exchange_halos(fields, blocks, 2)
    for b, o in zip(blocks, out, strict=True):
        np.testing.assert_allclose(o, f_ext[b.i_start: b.i_start + b.n_cells + 5],
                                   atol=1e-14)


def test_non_matching_blocks_halos_interpolate():
    from solver.grid.blocks import make_pipe_blocks

    def f(p):
        return (np.sin(60 * p[..., 1] + 0.3) * np.cos(45 * p[..., 2])
                + np.sin(2 * np.pi * p[..., 0] / 0.09))

    errs = []
    for n in (8, 16):
        blocks = make_pipe_blocks(4, [n, n * 3 // 2, n, n], n_axial=8, beta=0.9)
        flags = [(b.connections["i-"].matching, b.connections["i+"].matching)
                 for b in blocks]
        assert flags == [(True, False), (False, False), (False, True), (True, True)]
        out = exchange_halos([f(b.nodes) for b in blocks], blocks, 2)
        # the matching pair (3 ↔ 0) copies planes: exact
        h3 = halo_nodes(blocks, 3, 2)
        np.testing.assert_allclose(out[3], f(h3), atol=1e-14)
        errs.append(max(np.abs(out[b] - f(halo_nodes(blocks, b, 2))).max() for b in (0, 1, 2)))
        const = exchange_halos([np.full(b.shape, 2.5) for b in blocks], blocks, 2)
        assert max(np.abs(c - 2.5).max() for c in const) < 1e-13
    # bicubic: ≥ third order (the validation case measures ≈ 3.3–4)
    assert np.log2(errs[0] / errs[1]) > 3.0, errs


def test_locate_in_blocks_matches_global_location():
    from solver.grid.blocks import locate_in_blocks
    from solver.grid.locate import locate

    g = make_pipe(n_cross=8, n_axial=12, beta=0.9)
    blocks = split_axial(g, 4)
    rng = np.random.default_rng(2)
    n = 5000
    r = 0.024 * np.sqrt(rng.random(n))
    th = 2 * np.pi * rng.random(n)
    p = np.c_[rng.uniform(-0.05, 0.15, n), r * np.cos(th), r * np.sin(th)]
    cg, xg, sg = locate(g.nodes, p, period=g.length)
    b, c, x, s = locate_in_blocks(blocks, p, g.length)
    ok = sg == 0
    np.testing.assert_array_equal(s == 0, ok)
    starts = np.array([blk.i_start for blk in blocks])
    np.testing.assert_allclose(x[ok], xg[ok], atol=1e-9)
    # same global cell (a point on a block face may be given to either block)
    glob = c[ok, 0] + starts[b[ok]]
    face = np.any((xg[ok] < 1e-9) | (xg[ok] > 1 - 1e-9), axis=1)
    assert np.all((glob == cg[ok, 0]) | face)
    # warm start from the answer itself is a fixed point
    from solver.grid.locate import flat_cells
    b2, c2, _, s2 = locate_in_blocks(blocks, p, g.length, b, flat_cells(c, 9, 9))
    np.testing.assert_array_equal(b2[ok], b[ok])
    np.testing.assert_array_equal(c2[ok], c[ok])


def test_cell_metrics_affine_and_volume(pipe):
    from solver.grid.metrics import cell_metrics, cell_volumes

    rng = np.random.default_rng(4)
    A = np.eye(3) + 0.2 * rng.normal(size=(3, 3))
    idx = np.stack(np.meshgrid(*(np.arange(n) for n in (4, 5, 6)), indexing="ij"), -1)
    c = cell_metrics(idx @ A.T)
    np.testing.assert_allclose(c.jacobian, np.linalg.det(A), rtol=1e-12)
    np.testing.assert_allclose(c.dx_dxi, np.broadcast_to(A, c.dx_dxi.shape), atol=1e-12)
    cp = cell_metrics(pipe.nodes)
    assert cp.jacobian.shape == (8, 12, 12)
    np.testing.assert_array_equal(cp.jacobian, cell_volumes(pipe.nodes))
    assert cp.jacobian.min() > 0


def test_one_sided_clustering_is_reproduced_by_the_elliptic_solver():
    # a box block clustered toward the k = 0 face only: the TTM solution with φ from
    # the distribution is the algebraic grid itself, so the chosen first cell survives
    from solver.grid.elliptic import control_from_distribution, solve_elliptic
    from solver.grid.tfi import beta_for_first_cell, tanh_one_sided, tfi_3d

    n = 16
    t = tanh_one_sided(n, 3.0)
    s = np.linspace(0, 1, n)
    S, T, U = np.meshgrid(s, s, t, indexing="ij")
    x = np.stack([S, T, 0.5 * U], -1)
    # disturb the interior tangentially (vanishes on the faces, keeps cells unfolded)
    x[..., 0] += 0.01 * np.sin(np.pi * S) * np.sin(np.pi * T) * np.sin(np.pi * U)
    phi = np.zeros_like(x)
    phi[..., 2] = control_from_distribution(t)[None, None, :]
    r = solve_elliptic(x, phi, tol=1e-12)
    assert r.converged
    exact = tfi_3d(x, s, s, t)      # boundary faces untouched: the undisturbed box
    np.testing.assert_allclose(r.nodes, exact, atol=1e-10)
    assert r.nodes[5, 5, 1, 2] == pytest.approx(0.5 * t[1], rel=1e-8)
    assert beta_for_first_cell(n, 0.01) > 0


def test_face_area_vectors_close_every_cell(pipe):
    from solver.grid.metrics import face_area_vectors

    x = pipe.nodes + 1e-4 * np.random.default_rng(7).normal(size=pipe.nodes.shape)
    s0, s1, s2 = face_area_vectors(x)
    net = (s0[1:] - s0[:-1]) + (s1[:, 1:] - s1[:, :-1]) + (s2[:, :, 1:] - s2[:, :, :-1])
    scale = np.abs(s0).max()
    assert np.abs(net).max() < 1e-13 * scale        # algebraic identity, round-off only
    # the axial faces of the straight pipe tile the section: Σ |S0| = section area
    s0p = face_area_vectors(pipe.nodes)[0]
    np.testing.assert_allclose(s0p[0, ..., 0].sum(), np.pi * 0.025**2, rtol=0.02)
    assert np.all(s0p[..., 0] > 0)


def test_block_divergence_equals_global_divergence(pipe):
    # the fluid solver computes per block on halo-extended arrays (w = 2): on owned
    # planes the result must equal the global periodic computation
    ext = pipe.extended(2)
    glob_m = compute_metrics(ext, halo=2)
    u_ext = np.stack([np.sin(2 * np.pi * ext[..., 0] / pipe.length), ext[..., 1] * ext[..., 2],
                      np.cos(30 * ext[..., 1])], -1)
    glob = divergence(glob_m, u_ext)
    blocks = split_axial(pipe, 4)
    fields = [u_ext[2 + b.i_start: 2 + b.i_start + b.n_cells + 1] for b in blocks]
    for b, uh in zip(blocks, exchange_halos(fields, blocks, 2), strict=True):
        mb = compute_metrics(halo_nodes(blocks, b.index, 2), halo=2)
        db = divergence(mb, uh)
        s = slice(2 + b.i_start, 2 + b.i_start + b.n_cells + 1)
        np.testing.assert_allclose(db[mb.owned], glob[s], rtol=1e-10,
                                   atol=1e-10 * np.abs(glob).max())
