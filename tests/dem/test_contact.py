"""Contact parameters and input checks."""

import math

import numpy as np
import pytest

from solver.dem.contact import ContactModel, Species, damping_ratio, default_time_step, pair_tables
from solver.dem.insertion import pipe_bed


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


def test_pipe_bed_is_inside_and_non_overlapping():
    from scipy.spatial import cKDTree

    mix = [Species(0.002, 2000.0), Species(0.003, 2000.0)]
    pos, idx = pipe_bed(mix, [200, 100], 0.025, 0.09, np.random.default_rng(1))
    r = np.array([0.001, 0.0015])[idx]
    assert np.all(np.hypot(pos[:, 1], pos[:, 2]) + r <= 0.025 + 1e-12)
    pairs = cKDTree(pos).query_pairs(0.003, output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    assert np.all(d >= r[pairs[:, 0]] + r[pairs[:, 1]] - 1e-12)
    # the lower part of the pipe: below the axis on average
    assert np.mean(pos[:, 2]) < 0.0
