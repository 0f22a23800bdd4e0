"""DemSystem.state / restore: a checkpointed and restored run continues the original.

N + M steps straight must equal N steps, checkpoint, restore into a fresh system, M steps,
to 1e-12 relative in the positions (the restored run rebuilds its lists at the checkpoint,
the straight one does not, so contact sums may be re-ordered: round-off only). On one rank
a run that took the state at step N (and so rebuilt there too) must equal the restored run
bit for bit: any difference would be state missing from the checkpoint.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.dem.insertion import box_bed
from solver.dem.mpi_check import LX, LY, MIX, _system, restart
from solver.dem.system import FIELDS

N1, N2 = 300, 300


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def check(res: dict) -> None:
    ref = res["straight"]
    for how in ("restored", "checkpointed"):
        got = res[how]
        assert np.array_equal(got["gid"], ref["gid"])
        assert int(got["step"]) == N1 + N2
        assert float(got["time"]) == pytest.approx(float(ref["time"]), rel=1e-12)
        assert rel(got["pos"], ref["pos"]) < 1e-12
        assert rel(got["vel"], ref["vel"]) < 1e-8   # velocities: round-off, amplified


def test_restore_continues_the_run_on_one_rank():
    res = restart(None, N1, N2)
    check(res)
    for k in ("pos", "vel", "omega"):
        assert np.array_equal(res["restored"][k], res["checkpointed"][k]), k


def test_restore_keeps_springs_and_slots():
    rng = np.random.default_rng(2024)
    pos, idx = box_bed(MIX, [300, 100], LX, LY, 0.012, rng)
    a = _system(None, (0.0, 0.0, -9.81))
    a.add_particles(pos, idx)
    a.run(4000)     # ~19 ms: the lowest grains have landed and collide
    s = a.state()
    assert set(s.fields) == set(FIELDS) and s.step_count == 4000
    assert s.fields["partner_n"].max() > 0            # the settling bed has springs
    assert np.abs(s.fields["slot_hist"]).max() > 0    # and wall springs
    b = _system(None, (0.0, 0.0, -9.81))
    b.restore(s)
    b.rebuild()
    # The rebuild re-sorts rows: compare per gid.
    got = b.state()
    oa, ob = np.argsort(s.fields["gid"]), np.argsort(got.fields["gid"])
    for k in ("partner_n", "pos", "slot_hist"):
        assert np.array_equal(got.fields[k][ob], s.fields[k][oa]), k
    with pytest.raises(ValueError, match="lacks"):
        b.restore(type(s)(0.0, 0, {"gid": s.fields["gid"]}))


@pytest.mark.mpi
def test_restore_continues_the_run_on_two_ranks(tmp_path):
    from solver.parallel.launch import run_mpi

    out = tmp_path / "restart.npz"
    run_mpi(["solver.dem.mpi_check", "restart", "--steps", str(N1 + N2), "--out", str(out)],
            2, timeout=300)
    with np.load(out) as f:
        res: dict = {}
        for key in f.files:
            how, k = key.split("/")
            res.setdefault(how, {})[k] = f[key]
    check(res)
