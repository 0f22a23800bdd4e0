"""Particle → node deposition: conservation, the wall fold, the kernel's shape."""

import numpy as np
import pytest

from solver.coupling.deposition import KERNEL_CUTOFF, Deposition, fold_walls, spread
from solver.fluid.geometry import from_periodic_grid
from solver.grid.locate import locate
from solver.grid.pipe import make_pipe
from solver.parallel.halo import PeriodicExchange

LENGTH = 0.09
RADIUS = 0.025


@pytest.fixture(scope="module")
def pipe():
    grid = make_pipe(diameter=2 * RADIUS, length=LENGTH, n_axial=24, n_cross=16,
                     first_cell=1e-3)
    block = from_periodic_grid(grid, 3)
    return grid, block, PeriodicExchange(block.ni, 3)


def scattered(n, rng, r_max=RADIUS - 1.2e-3):
    """Particles everywhere: near the axis, on the wall's first cells, across the seam."""
    r = r_max * np.sqrt(rng.uniform(0.0, 1.0, n))
    r[: n // 4] = r_max                     # touching the first cell at the wall
    th = rng.uniform(0.0, 2 * np.pi, n)
    x = rng.uniform(-0.004, LENGTH + 0.004, n)   # some beyond either end of the period
    x[: n // 8] = rng.choice([-1e-4, LENGTH - 1e-4, LENGTH + 1e-4], n // 8)
    return np.column_stack([x, r * np.cos(th), r * np.sin(th)])


def test_sums_conserved_to_round_off(pipe):
    grid, block, ex = pipe
    rng = np.random.default_rng(3)
    pos = scattered(400, rng)
    vol = rng.uniform(4e-9, 1.4e-8, len(pos))
    force = rng.normal(size=(len(pos), 3)) * 1e-4
    cells, _, status = locate(grid.nodes, pos, period=grid.length)
    assert np.all(status == 0)
    dep = Deposition(grid, block, ex, bandwidth=6e-3)
    solid, source = dep.deposit(pos, vol, force, cells)
    # The identities the liquid relies on: sum C V = sum V_p, sum R V = sum F.
    assert abs(solid.sum() - vol.sum()) <= 1e-13 * vol.sum()
    np.testing.assert_allclose(source.sum(axis=(1, 2, 3)), force.sum(axis=0),
                               rtol=0, atol=1e-13 * np.abs(force).sum())
    assert solid.min() >= 0.0
    # nothing left on the Dirichlet wall rows of the momentum equation
    for wall in (source[:, :, 0], source[:, :, -1], source[:, :, :, 0], source[:, :, :, -1]):
        assert np.all(wall == 0.0)


def test_wall_nodes_receive_and_fold(pipe):
    """A grain on the wall deposits onto wall nodes; the fold moves all of it inside."""
    grid, block, ex = pipe
    dep = Deposition(grid, block, ex, bandwidth=6e-3)
    pos = np.array([[0.03, 0.0, -(RADIUS - 1.05e-3)]])
    cells, _, _ = locate(grid.nodes, pos, period=grid.length)
    nj, nk = grid.nodes.shape[1:3]
    h = dep.exchange.halo
    solid = np.zeros((block.ni + 2 * h, nj, nk))
    source = np.zeros((3,) + solid.shape)
    spread(pos, np.ones(1), np.array([[0.0, 0.0, 1.0]]), cells, dep.plane_x, dep.period,
           dep.section, dep.section_volume, dep.cand_start, dep.cand_nodes, dep.bandwidth,
           dep.window, 0, block.ni, h, solid, source)
    on_walls = (source[2, :, 0].sum() + source[2, :, -1].sum() + source[2, :, 1:-1, 0].sum()
                + source[2, :, 1:-1, -1].sum())
    assert on_walls > 0.05      # a fair share lands on wall nodes before the fold
    fold_walls(source)
    assert source[2].sum() == pytest.approx(1.0, abs=1e-14)
    assert source[2, :, [0, -1]].sum() == 0.0 and source[2, :, :, [0, -1]].sum() == 0.0


def test_kernel_is_the_gaussian(pipe):
    """Far from walls the deposited density is V_p exp(-r²/b²) / (c π^{3/2} b³).

    c = P(chi_3 < 2 sqrt 2) = 0.9540 is the part of the Gaussian inside the cut
    (KERNEL_CUTOFF b); the rest is renormalised onto the inside. The discrete kernel
    sums the Gaussian on the grid's nodes instead of integrating it, so the density is
    compared with 4% tolerance on a grid with cells ~ b/2 (the midpoint-rule error of a
    Gaussian sampled at h = b/2 is below 1%; the clustered section's larger cells at the
    axis are about 0.6 b).
    """
    grid, block, ex = pipe
    b = 8e-3
    assert KERNEL_CUTOFF == 2.0
    dep = Deposition(grid, block, ex, bandwidth=b)
    pos = np.array([[0.045, 0.0, 0.0]])
    cells, _, _ = locate(grid.nodes, pos, period=grid.length)
    solid, _ = dep.deposit(pos, np.ones(1), np.zeros((1, 3)), cells)
    density = solid / block.volume[block.owned]
    x = block.x[:, block.owned]
    r2 = ((x - pos[0][:, None, None, None]) ** 2).sum(axis=0)
    inside = np.sqrt(r2) < 1.5 * b
    c = 0.9540
    expected = np.exp(-r2 / b**2) / (c * np.pi**1.5 * b**3)
    np.testing.assert_allclose(density[inside], expected[inside], rtol=0.04)


def test_bandwidth_below_the_cells_is_refused(pipe):
    grid, block, ex = pipe
    with pytest.raises(ValueError, match="coupling.bandwidth"):
        Deposition(grid, block, ex, bandwidth=1e-3)


def test_blocks_thinner_than_the_kernel_are_refused_naming_the_fields():
    """4 ranks of 4 planes cannot hold the 5-plane halo of a 6 mm kernel on 5.6 mm cells."""
    from solver.parallel.halo import split_axis

    grid = make_pipe(diameter=2 * RADIUS, length=LENGTH, n_axial=16, n_cross=12,
                     first_cell=3e-3)
    block = from_periodic_grid(grid, 3, 0, 4)

    class FourRanks(PeriodicExchange):      # the layout's arithmetic, without MPI
        def with_halo(self, halo):
            counts = split_axis(16, 4)[1]
            if min(counts) < halo:
                raise ValueError("thinner than the halo")
            return self

    with pytest.raises(ValueError, match=r"coupling\.bandwidth: .*\(geometry\.n_axial\)"):
        Deposition(grid, block, FourRanks(4, 3), bandwidth=6e-3)
