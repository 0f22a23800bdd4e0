"""coupling.implicit_drag: the liquid takes the grains' drag locally and implicitly
(solver.coupling.sides.ParticleSide.scatter_drag, FluidSolver.particle_drag)."""

import numpy as np
import pytest

from solver.validation.coupling import bed_model


def _fall(model, steps: int) -> tuple[float, np.ndarray]:
    p = model.particles.p
    z0 = p.pos[:p.n_own, 2].copy()
    for _ in range(steps):
        model.advance(1)
    return float((z0 - p.pos[:p.n_own, 2]).mean()), model.liquid.u.copy()


def test_the_check_bed_falls_alike_with_the_drag_taken_implicitly():
    """90 grains released into water at rest under the drive (the coupled check bed), 60
    liquid steps (14 ms): the grains' mean fall (0.36 mm) and the liquid's largest axial
    velocity with the drag taken locally and implicitly are the explicit exchange's
    within 1e-3 (measured: 2e-6 and 1e-4). Both exchange the same drag for a liquid that
    varies smoothly over a cell; this checks that the implicit form is the same physics
    there, not how much it damps where the liquid does not vary smoothly (the fluid-level
    tests do that)."""
    explicit, u_e = _fall(bed_model(), 60)
    implicit, u_i = _fall(bed_model(implicit_drag=True), 60)
    assert explicit > 2e-4
    assert implicit == pytest.approx(explicit, rel=1e-3)
    assert np.abs(u_i[0]).max() == pytest.approx(np.abs(u_e[0]).max(), rel=1e-3)


def test_the_liquid_gets_the_grains_drag_coefficients_and_momentum():
    """After an interval the scattered drag holds Σ c_i and Σ c_i (v_i − u′_i) of the
    grains (the wall nodes' c dropped: it multiplies the wall's zero velocity, so what
    the liquid loses is still Σ c_i u_f(x_i)); its c is positive only near grains."""
    model = bed_model(implicit_drag=True)
    model.advance(1)
    model.advance(1)
    side = model.coupling.particle_side
    p, n = model.particles.p, model.particles.p.n_own
    out = side.scatter_drag()
    assert out.shape[0] == 4
    k_sum = out[0].sum()
    assert 0.5 * p.drag_coefficient[:n].sum() < k_sum <= p.drag_coefficient[:n].sum() * (1 + 1e-12)
    np.testing.assert_allclose(out[1:].sum(axis=(1, 2, 3)), p.drag_momentum[:n].sum(axis=0),
                               rtol=1e-10, atol=1e-18)
    assert (out[0] >= 0).all() and (out[0] == 0).any()


def test_the_implicit_drag_needs_the_colocated_layout():
    """The concurrent layout hands the liquid ranks the reaction alone: refused, naming
    the field; colocated, the option is read into the coupling's config."""
    import tomllib
    from pathlib import Path

    import solver.cases
    from solver.cases.schema import CaseError, apply_overrides, parse_case, to_coupling

    shipped = Path(solver.cases.__file__).with_name("oscillating_pipe.toml")
    data = tomllib.loads(shipped.read_text())
    on = {"coupling.implicit_drag": True}
    assert to_coupling(parse_case(apply_overrides(data, on))).implicit_drag
    assert not to_coupling(parse_case(data)).implicit_drag
    with pytest.raises(CaseError, match="coupling.implicit_drag"):
        parse_case(apply_overrides(data, {**on, "coupling.layout": "concurrent"}))
