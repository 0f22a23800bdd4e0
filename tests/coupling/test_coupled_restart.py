"""A coupled run checkpointed and resumed is bit-for-bit the run that went on."""

import numpy as np
import pytest

from solver.validation.coupling import _mpi_npz
from solver.validation.mpi.coupling import restart


def _assert_bitwise(res):
    names = [k[2:] for k in res if k.startswith("a_")]
    assert {"particle_pos", "particle_vel", "liquid_u", "liquid_p"} <= set(names)
    for k in names:
        assert np.array_equal(res["a_" + k], res["b_" + k]), k


def test_restart_is_bitwise_on_one_rank(tmp_path):
    out = tmp_path / "r.npz"
    restart(None, str(out), steps=12, at=5)
    with np.load(out) as f:
        _assert_bitwise({k: f[k] for k in f.files})


@pytest.mark.mpi
def test_restart_is_bitwise_on_two_ranks():
    _assert_bitwise(_mpi_npz(2, "restart", "--steps", "12", "--at", "5"))
