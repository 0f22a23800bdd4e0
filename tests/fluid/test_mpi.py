"""Serial equals parallel: the fluid on 2 and 4 axial blocks over MPI (oversubscribed)."""

import pytest

from solver.validation import run_case

pytestmark = [pytest.mark.mpi, pytest.mark.validation]


def test_decomposition_fluid_matches_serial():
    ms = run_case("decomposition-fluid", reduced=True)
    assert len(ms) == 4
    failed = [(m.name, m.measured) for m in ms if not m.passed]
    assert not failed, failed
