"""The compiled two-rank step loop (solver.parallel.compiled, kernels.two_rank_loop) against
the Python loop it replaces.

Two ranks step through ``kernels.two_rank_loop``: the ghost rows pack, swap (``MPI_Sendrecv``
called from compiled code) and unpack inside it, the rebuild vote rides in
the same message, and the loop returns to Python only for a rebuild.
``SEGSIM_COMPILED_EXCHANGE=0`` takes the Python loop (mpi4py's ``Sendrecv``) instead. On
the decomposition check's flowing bed (sheared grains crossing slab faces and the seam,
several rebuilds) both must give the same run: the same rebuild count and crossings, and
the same state to round-off. Not bit for bit: the compiled loop compiles the step kernel
into itself, and with fastmath LLVM may contract its arithmetic otherwise than in the
stand-alone kernel (docs/dem.md, "Round-off and numba's cache"); measured 0 here on
AMD EPYC, asserted below 1e-10 per particle, the decomposition check's own bound.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.validation.dem import state_difference
from solver.validation.problems import BED_LX

STEPS = 600


def _run(tmp_path, compiled: bool) -> dict:
    from solver.parallel.launch import run_mpi

    out = tmp_path / f"compiled_{int(compiled)}.npz"
    run_mpi(["solver.validation.mpi.dem", "equality", "--steps", str(STEPS), "--out", str(out)],
            2, timeout=300, env={"SEGSIM_COMPILED_EXCHANGE": "1" if compiled else "0"})
    with np.load(out) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.mpi
def test_compiled_two_rank_loop_equals_the_python_loop(tmp_path):
    python, compiled = _run(tmp_path, False), _run(tmp_path, True)
    assert not python["compiled_loop"] and compiled["compiled_loop"]
    assert int(python["rebuilds"]) >= 3            # the run rebuilt: votes were taken
    assert int(python["face_crossings"]) > 0       # grains changed rank
    for k in ("rebuilds", "seam_crossings", "face_crossings"):
        assert int(compiled[k]) == int(python[k]), k
    assert np.array_equal(compiled["gid"], python["gid"])
    assert state_difference(compiled, python, BED_LX) < 1e-10
    # the energy history step by step (every 25 steps), to the same round-off
    assert np.allclose(compiled["energy"], python["energy"], rtol=1e-10, atol=0.0)


def test_no_compiled_swap_without_two_mpi_ranks():
    from solver.parallel.comm import SerialComm
    from solver.parallel.compiled import ghost_swap

    assert ghost_swap(None) is None
    assert ghost_swap(SerialComm()) is None
