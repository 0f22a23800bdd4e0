"""Serial equals parallel: the fluid on 2 and 4 axial blocks over MPI (oversubscribed)."""

import pytest

from solver.validation import run_case

pytestmark = [pytest.mark.mpi, pytest.mark.validation]


def test_decomposition_fluid_matches_serial():
    ms = run_case("decomposition-fluid", reduced=True)
    # u, p on 2 and 4 ranks; u, p of the non-matching split (2 vs 4 ranks)
    assert len(ms) == 6
    failed = [(m.name, m.measured) for m in ms if not m.passed]
    assert not failed, failed
