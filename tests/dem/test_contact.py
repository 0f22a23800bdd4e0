"""Contact parameters and input checks."""

import math

import numpy as np
import pytest

from solver.dem.contact import (
    LAW_ETA_N,
    LAW_ETA_T,
    LAW_FRICTION,
    LAW_K_N,
    LAW_K_T,
    ContactModel,
    Species,
    damping_ratio,
    default_time_step,
    pair_tables,
)
from solver.dem.insertion import pipe_bed
from solver.dem.kernels import spring_dashpot


def test_damping_ratio_gives_restitution():
    # e = exp(-ζ π / sqrt(1 - ζ²)) for the linear spring-dashpot
    for e in (0.1, 0.5, 0.9):
        z = damping_ratio(e)
        assert math.exp(-z * math.pi / math.sqrt(1 - z * z)) == pytest.approx(e, rel=1e-12)
    assert damping_ratio(1.0) == 0.0


def test_tables_and_time_step():
    s, big = Species(0.002, 2000.0), Species(0.003, 2000.0)
    t = pair_tables([s, big], ContactModel(k_n=5000.0, restitution=0.6))
    assert t.k_n.shape == (3, 3)
    m_s = s.mass
    assert t.m_eff[0, 0] == pytest.approx(m_s / 2)
    assert t.m_eff[0, 2] == pytest.approx(m_s)          # against a wall
    # the shortest contact is the lightest pair (S-S)
    dt = default_time_step(t)
    assert dt == pytest.approx(t.contact_time[0, 0] / 20)
    assert np.all(t.contact_time[:2, :2] > 0)


@pytest.mark.parametrize("kwargs, field", [
    ({"k_n": -1.0}, "k_n"), ({"restitution": 1.5}, "restitution"),
    ({"friction": -0.1}, "friction"), ({"restitution": None}, "restitution"),
])
def test_bad_contact_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ContactModel(**kwargs)


def test_bad_species_name_the_field():
    with pytest.raises(ValueError, match="diameter"):
        Species(-0.002, 2000.0)
    with pytest.raises(ValueError, match="density"):
        Species(0.002, 0.0)


def test_too_many_particles_for_the_pipe():
    with pytest.raises(ValueError, match="do not fit"):
        pipe_bed([Species(0.003, 2000.0)], [100000], 0.025, 0.09, np.random.default_rng(0))


def periodic_overlaps(pos: np.ndarray, radius: np.ndarray, period: float) -> np.ndarray:
    """Overlap depths (m) of every overlapping pair, x periodic (minimum image), by brute force.

    All n² pairs, independent of the insertion's own binning.
    """
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= period * np.round(d[..., 0] / period)
    depth = radius[:, None] + radius[None, :] - np.linalg.norm(d, axis=-1)
    i, j = np.triu_indices(len(pos), k=1)
    depth = depth[i, j]
    return depth[depth > 0.0]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reference_mix_inserts_without_overlap_across_the_seam(seed):
    # The shipped settling mix in the 50 x 90 mm pipe: seeds 0-2 gave 7-11 pairs overlapping
    # across the periodic seam by up to 2 mm before insertion tested the images.
    from solver.cases.run import resolve_case_path
    from solver.cases.schema import load_case

    spec = load_case(resolve_case_path("settling_bed"), ranks=1)
    mix = [Species(s.diameter, s.density) for s in spec.species]
    radius, length = 0.5 * spec.geometry.pipe_diameter, spec.geometry.pipe_length
    pos, idx = pipe_bed(mix, [s.count for s in spec.species], radius, length,
                        np.random.default_rng(seed))
    r = np.array([0.5 * s.diameter for s in mix])[idx]
    assert len(pos) == 1600
    assert np.all((pos[:, 0] >= 0.0) & (pos[:, 0] < length))
    assert np.all(np.hypot(pos[:, 1], pos[:, 2]) + r <= radius + 1e-12)
    # exact zero: insertion rejects any d < r_i + r_j, images included
    assert periodic_overlaps(pos, r, length).size == 0
    assert np.mean(pos[:, 2]) < 0.0      # the lower part of the pipe


def test_periodic_box_bed_has_no_overlap_across_the_seam():
    from solver.dem.insertion import box_bed

    mix = [Species(0.002, 2000.0), Species(0.003, 2000.0)]
    # dense enough (solid fraction 0.22) that the seam is crowded
    pos, idx = box_bed(mix, [300, 100], 0.05, 0.02, 0.012, np.random.default_rng(2024))
    r = np.array([0.001, 0.0015])[idx]
    assert periodic_overlaps(pos, r, 0.05).size == 0


def test_overlap_check_sees_the_seam():
    # the check itself: a pair 0.5 mm apart through the seam overlaps, in the open it does not
    pos = np.array([[0.0002, 0.0, 0.0], [0.0897, 0.0, 0.0]])
    r = np.array([0.001, 0.001])
    assert periodic_overlaps(pos, r, 0.09) == pytest.approx([0.0015])
    assert periodic_overlaps(pos, r, 1.0).size == 0


def test_pair_law_table_rows():
    t = pair_tables([Species(0.002, 2000.0), Species(0.003, 2000.0)],
                    ContactModel(k_n=5000.0, restitution=0.6, friction_wall=0.3))
    assert t.law.shape == (3, 3, 5) and t.law.flags.c_contiguous
    for col, table in zip((LAW_K_N, LAW_K_T, LAW_ETA_N, LAW_ETA_T, LAW_FRICTION),
                          (t.k_n, t.k_t, t.eta_n, t.eta_t, t.friction), strict=True):
        assert np.array_equal(t.law[:, :, col], table)


@pytest.mark.parametrize("tilt", [1e-9, 1e-6, 3e-4, 2e-3, 0.1, 0.7])
def test_spring_rotation_keeps_its_length(tilt):
    # The stored spring is projected into the new tangent plane and rescaled to its old
    # length: by the series 1 + ε/2 + 3ε²/8 for ε = (ξ·n)²/|ξ|² below 1e-6 (tilt below
    # 1e-3 rad), by the square root above. With no relative motion and no sliding the
    # new spring must be perpendicular to n and as long as the old one, to round-off
    # (a few ulps: 1e-15 relative); dropping the series' ε² term would show at tilt 3e-4
    # as 3e-15, the series used at tilt 0.1 (ε = 0.01) as 3e-7.
    rng = np.random.default_rng(int(tilt * 1e9) % 1000)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u = np.cross(n, rng.normal(size=3))
        u /= np.linalg.norm(u)
        xi = 1e-6 * (np.cos(tilt) * u + np.sin(tilt) * n)     # tilted out of the plane
        out = spring_dashpot(*n, 1e-5, 0.0, 0.0, 0.0, *xi, 5000.0, 1400.0, 0.1, 0.05,
                             1e6, 1e-5)
        h = np.array(out[6:9])
        assert abs(h @ n) <= 1e-15 * np.linalg.norm(xi)
        assert np.linalg.norm(h) == pytest.approx(np.linalg.norm(xi), rel=1e-15)
