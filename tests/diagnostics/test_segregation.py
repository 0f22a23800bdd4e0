"""Segregation metrics on hand-made arrangements whose answers follow from their geometry."""

from __future__ import annotations

import numpy as np
import pytest

from solver.diagnostics import segregation as seg

R, L = 0.025, 0.09                 # the reference pipe (m)
D = np.array([0.002, 0.003])       # S, L diameters (m)
S_, L_ = 0, 1


def lattice(spacing: float, z_b: float, rows: int, species=None) -> tuple[np.ndarray,
                                                                          np.ndarray]:
    """A square lattice at height z_b filling the pipe's length (L / spacing columns) and
    ``rows`` rows centred on y = 0; species: an int, or a function of (column, row)."""
    nx = round(L / spacing)
    i, j = np.meshgrid(np.arange(nx), np.arange(rows), indexing="ij")
    pos = np.stack([(i.ravel() + 0.5) * spacing, (j.ravel() - (rows - 1) / 2) * spacing,
                    np.full(i.size, z_b - R)], axis=1)
    sp = (np.full(i.size, species) if isinstance(species, int)
          else species(i.ravel(), j.ravel()))
    return pos, sp.astype(np.int64)


def stack(*layers):
    return (np.concatenate([p for p, _ in layers]), np.concatenate([s for _, s in layers]))


def l_on_s():
    # S directly under every L, so that each S top point is under an L.
    return stack(lattice(3e-3, 1.0e-3, 8, S_), lattice(3e-3, 2e-3 + 1.5e-3, 8, L_))


def s_on_l():
    return stack(lattice(3e-3, 1.5e-3, 8, L_), lattice(3e-3, 3e-3 + 1.0e-3, 8, S_))


def checkerboard():
    # Two layers at 1.5 and 4.5 mm, species alternating along x, y and between layers:
    # both species at the same heights, half of each in the top layer.
    return stack(lattice(2.5e-3, 1.5e-3, 8, lambda i, j: (i + j) % 2),
                 lattice(2.5e-3, 4.5e-3, 8, lambda i, j: (i + j + 1) % 2))


def metrics(pos, sp, **kw):
    return seg.segregation_metrics(pos, sp, D, R, L, **kw)


# ------------------------------------------------------------------------ distributions
def test_band_edges_span_the_diameter_in_whole_bands():
    e = seg.band_edges(R)
    assert e[0] == 0.0 and e.size == 51 and np.allclose(np.diff(e), 1e-3)
    e = seg.band_edges(R, 0.003)                     # 50 / 3: the last band passes the top
    assert e[-1] >= 2 * R > e[-2]
    assert np.allclose(seg.band_centres(R)[:2], [0.5e-3, 1.5e-3])


def test_bands_of_random_grains_sum_to_100_per_species():
    rng = np.random.default_rng(4)
    n = 3000
    rr = (R - 2e-3) * np.sqrt(rng.random(n))        # inside the pipe's cross-section
    a = 2 * np.pi * rng.random(n)
    pos = np.stack([L * rng.random(n), rr * np.cos(a), rr * np.sin(a)], axis=1)
    sp = (rng.random(n) < 0.3).astype(int)
    dist = seg.vertical_distribution(pos, sp, 3, R)   # species 2 has no grains
    assert dist.shape == (3, 50)
    assert np.allclose(dist[:2].sum(axis=1), 100.0)
    assert np.isnan(dist[2]).all()


def test_each_grain_lands_in_the_band_of_its_centre_height():
    zb = np.array([0.4, 1.5, 1.7, 6.2, 6.9, 6.5]) * 1e-3
    pos = np.stack([np.zeros(6), np.zeros(6), zb - R], axis=1)
    dist = seg.vertical_distribution(pos, np.zeros(6, int), 1, R)[0]
    expected = np.zeros(50)
    for k in np.floor(zb * 1e3).astype(int):
        expected[k] += 100 / 6
    assert np.allclose(dist, expected)


def test_distribution_change_from_the_reverse_arrangement_conserves_each_species():
    a, b = metrics(*l_on_s()), metrics(*s_on_l())
    change = seg.distribution_change(a["distribution"], b["distribution"])
    assert np.allclose(change.sum(axis=1), 0.0)      # both rows sum to 100
    assert change[L_, 3] > 0 and change[L_, 1] < 0   # L moved from 1.5 mm up to 3.5 mm
    assert np.allclose(metrics(*l_on_s(), initial=b["distribution"])["distribution_change"],
                       change)
    assert np.allclose(a["distribution_change"], 0.0)   # no initial: it is its own t = 0


# ------------------------------------------------------------------ mean height, index
def test_index_is_positive_with_l_on_top_and_negative_below():
    up, down = metrics(*l_on_s()), metrics(*s_on_l())
    assert np.allclose(up["mean_height"], [1.0e-3, 3.5e-3])
    assert up["segregation_index"] == pytest.approx((3.5e-3 - 1.0e-3) / D.mean())
    assert down["segregation_index"] == pytest.approx((1.5e-3 - 4.0e-3) / D.mean())
    assert up["segregation_index"] > 0 > down["segregation_index"]


def test_index_of_a_mixed_lattice_is_zero_and_grows_one_per_diameter_of_lift():
    pos, sp = checkerboard()
    assert metrics(pos, sp)["segregation_index"] == pytest.approx(0.0, abs=1e-12)
    lifted = pos.copy()
    lifted[sp == L_, 2] += D.mean()
    assert metrics(lifted, sp)["segregation_index"] == pytest.approx(1.0)


def test_index_of_a_random_mix_is_near_zero():
    rng = np.random.default_rng(7)
    n = 2000
    pos = np.stack([L * rng.random(n), 0.01 * (rng.random(n) - 0.5),
                    -R + 0.0015 + 0.01 * rng.random(n)], axis=1)
    sp = (rng.random(n) < 1 / 3).astype(int)
    h = seg.mean_heights(pos, sp, 2, R)
    # Standard error of the difference of the means: ~0.13 mm, ~0.05 d.
    assert abs(seg.segregation_index(h, D)) < 0.25


def test_size_pair_defaults_to_the_extreme_diameters_and_refuses_ties():
    assert seg.size_pair([0.002, 0.004, 0.003]) == (1, 0)
    with pytest.raises(ValueError, match="largest"):
        seg.size_pair([0.003, 0.003, 0.002])
    assert seg.size_pair([0.003, 0.003, 0.002], large=0) == (0, 2)
    with pytest.raises(ValueError, match="different"):
        seg.size_pair([0.002, 0.003], large=1, small=1)
    h = np.array([1e-3, 5e-3, 3e-3])
    assert seg.segregation_index(h, [0.002, 0.003, 0.003], large=2, small=0) == \
        pytest.approx(2e-3 / 2.5e-3)


def test_one_species_has_no_index():
    pos, _ = lattice(3e-3, 1.5e-3, 4, 0)
    m = seg.segregation_metrics(pos, np.zeros(len(pos), int), D[:1], R, L)
    assert np.isnan(m["segregation_index"])
    assert np.allclose(m["visible_fraction"], 1.0)


# ---------------------------------------------------------------------------- top view
def test_only_the_top_layer_is_seen():
    up, down, mix = metrics(*l_on_s()), metrics(*s_on_l()), metrics(*checkerboard())
    assert np.allclose(up["visible_fraction"], [0.0, 1.0])
    assert np.allclose(up["visible_area_fraction"], [0.0, 1.0])   # S discs under L discs
    assert np.allclose(down["visible_fraction"], [1.0, 0.0])
    # L's rim shows around each S above it, but no L top point does.
    assert 0 < down["visible_area_fraction"][L_] < 1
    assert np.allclose(mix["visible_fraction"], [0.5, 0.5])
    # A mixed surface of equal numbers shows more of L's larger discs: at least their
    # areas' 9 : 4 (the lower layer only adds L rims around the top S grains).
    assert 9 / 13 - 0.01 < mix["visible_area_fraction"][L_] < 1


def test_visible_grains_are_those_of_the_top_layer():
    pos, sp = checkerboard()
    view = seg.top_view(pos, sp, D, R, L)
    seen = seg.visible_particles(view, pos)
    assert np.array_equal(seen, pos[:, 2] > -R + 3e-3)


def test_top_view_heights_are_the_sphere_surfaces():
    pos, sp = lattice(3e-3, 1.5e-3, 8, L_)
    view = seg.top_view(pos, sp, D, R, L)
    h = view.height[np.isfinite(view.height)]
    assert h.max() <= 3e-3 + 1e-12 and h.min() > 1.5e-3   # between centre and top
    # Centre pixel of a grain: its top, to within the pixel's offset from the centre.
    i, j = view.pixel_of(pos[:, 0], pos[:, 1])
    assert np.allclose(view.height[i, j], 3e-3, atol=D[0] / 500)


def test_top_view_wraps_across_the_periodic_seam():
    # A high L just before x = L hides the top of a low S just after x = 0.
    pos = np.array([[L - 0.3e-3, 0.0, 5e-3 - R], [0.3e-3, 0.0, 2e-3 - R]])
    sp = np.array([L_, S_])
    view = seg.top_view(pos, sp, D, R, L)
    assert seg.visible_particles(view, pos).tolist() == [True, False]
    i, j = view.pixel_of(0.3e-3, 0.0)
    assert view.owner[i, j] == 0
    # The same arrangement one period to the left, and shifted by half the length.
    assert np.array_equal(seg.top_view(pos - [L, 0, 0], sp, D, R, L).owner, view.owner)
    nx = view.owner.shape[0]
    shifted = seg.top_view(pos + [(nx // 2) * view.pixel_x, 0, 0], sp, D, R, L)
    assert np.array_equal(shifted.owner, np.roll(view.owner, nx // 2, axis=0))


# ------------------------------------------------------------------------------ surface
def test_axial_bins_tile_the_length():
    e = seg.axial_bin_edges(L, 0.004)                   # 22.5 -> 22 bins
    assert e[0] == 0.0 and e[-1] == L and e.size == 23
    assert np.allclose(seg.axial_bin_centres(L, 0.003), (np.arange(30) + 0.5) * 0.003)


def test_a_flat_bed_has_a_flat_surface_and_a_step_is_recovered():
    def column_layers(n_left, n_right):
        layers = []
        for k in range(max(n_left, n_right)):
            p, s = lattice(3e-3, 1.5e-3 + 3e-3 * k, 8, L_)
            keep = np.where(p[:, 0] < L / 2, k < n_left, k < n_right)
            layers.append((p[keep], s[keep]))
        return stack(*layers)

    flat = metrics(*column_layers(2, 2))["surface_height"]
    assert flat.shape == (30,)
    assert np.ptp(flat) < 1e-6
    # Below the tops (6 mm), above the top layer's centres (4.5 mm).
    assert 4.5e-3 < flat.mean() < 6e-3
    step = metrics(*column_layers(2, 3))["surface_height"]
    left, right = step[:15], step[15:]
    assert np.ptp(left) < 1e-6 and np.ptp(right) < 1e-6
    assert right.mean() - left.mean() == pytest.approx(3e-3, abs=1e-5)
    assert np.allclose(left, flat[:15])


def test_the_surface_ignores_a_single_grain_above_the_bed():
    pos, sp = lattice(3e-3, 1.5e-3, 8, L_)
    base = metrics(pos, sp)["surface_height"]
    lifted = np.vstack([pos, [[0.0445, 0.0, 12e-3 - R]]])
    one = metrics(lifted, np.append(sp, S_))["surface_height"]
    # It covers ~4 % of two bins, 7.5 mm above the bed's tops: the median barely moves.
    assert np.abs(one - base).max() < 0.05e-3


def test_an_empty_bin_has_no_surface():
    pos, sp = lattice(3e-3, 1.5e-3, 8, L_)
    keep = pos[:, 0] > 0.01
    h = metrics(pos[keep], sp[keep])["surface_height"]
    assert np.isnan(h[:3]).all() and np.isfinite(h[4:]).all()


def test_metrics_have_the_documented_keys_and_shapes():
    m = metrics(*checkerboard())
    assert tuple(m) == seg.METRIC_NAMES
    assert m["distribution"].shape == (2, 50) and m["mean_height"].shape == (2,)
    assert np.ndim(m["segregation_index"]) == 0 and m["surface_height"].shape == (30,)
