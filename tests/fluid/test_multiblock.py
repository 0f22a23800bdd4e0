"""Pipes of grid blocks with different sections: interface interpolation, conservation."""

import numpy as np
import pytest

from solver.fluid.multiblock import _section, interpolation_matrix, nonmatching_pipe
from solver.grid.pipe import make_pipe

R = 0.025


def _sections(n_donor: int, n_receiver: int) -> tuple[np.ndarray, np.ndarray]:
    return tuple(_section(make_pipe(n_axial=4, n_cross=n, first_cell=None, beta=1.2).nodes)
                 for n in (n_donor, n_receiver))


def _smooth(sec: np.ndarray) -> np.ndarray:
    y, z = sec[..., 1], sec[..., 2]
    return (np.exp(y / R) * (1 + (z / R) ** 2)).ravel()


def test_interpolation_matrix_is_exact_for_constants_and_converges():
    errors = []
    for nd, nr in ((8, 12), (16, 24)):
        donor, receiver = _sections(nd, nr)
        w = interpolation_matrix(donor, receiver)
        assert w.shape == (receiver.shape[0] * receiver.shape[1], donor.shape[0] * donor.shape[1])
        # rows sum to one: a constant (e.g. a uniform pressure) crosses unchanged
        np.testing.assert_allclose(w @ np.ones(w.shape[1]), 1.0, rtol=0, atol=1e-13)
        exact = _smooth(receiver)
        errors.append(np.abs(w @ _smooth(donor) - exact).max() / np.abs(exact).max())
    # the fluid scheme is second order; the interface must not lower it (measured 2.4-2.6:
    # the cubic stencils lose some order near the four degenerate section corners)
    order = np.log2(errors[0] / errors[1])
    assert order > 2.0, (errors, order)


def test_nonmatching_pipe_rejects_bad_layouts_before_touching_mpi():
    with pytest.raises(ValueError, match="n_cross"):
        nonmatching_pipe(None, (8,), (1,), 16)
    with pytest.raises(ValueError, match="ranks_per_block"):
        nonmatching_pipe(None, (8, 12), (1,), 16)
    with pytest.raises(ValueError, match="n_axial"):
        nonmatching_pipe(None, (8, 12), (1, 1), 15)


def test_interface_needs_a_prismatic_stretch():
    from solver.grid.shapes import make_constriction

    with pytest.raises(ValueError, match="prismatic"):
        _section(make_constriction(depth=0.2, n_axial=8, n_cross=8).nodes)


@pytest.mark.mpi
@pytest.mark.parametrize("spec, n_axial", [("8,12/1,1", 16), ("8,12,16/1,1,1", 24)])
def test_interface_operator_is_conservative_over_mpi(tmp_path, spec, n_axial):
    """Two or three blocks of different sections, one rank each, ghosts across interfaces."""
    from solver.parallel.launch import run_mpi

    out = tmp_path / "interface.npz"
    ranks = spec.count(",") // 2 + 1
    run_mpi(["solver.validation.mpi.fluid", str(out), "--interface-check", "--n-axial",
             str(n_axial), "--nonmatching", spec], ranks, timeout=600)
    got = np.load(out)
    # the pressure operator annihilates constants (interpolation weights sum to one) ...
    assert got["null_constant"] < 1e-13
    # ... and its divergence telescopes to zero over the domain: what leaves one block
    # through the interface enters the other (the interface flux is single-valued)
    assert got["conservation"] < 1e-13
    # interpolated ghost layers: accurate and converging at better than second order
    e = got["fill_error_interior"]
    assert e[0] < 1e-2 and np.log2(e[0] / e[1]) > 2.0, e
    # the two-stage preconditioner keeps the pressure iterations nearly flat under
    # refinement (measured 6 -> 7; block Jacobi alone went 21 -> 40)
    it = got["iterations"]
    assert it[1] <= it[0] + 3, it
