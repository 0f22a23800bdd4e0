"""Generator of the reference pipe: a square computational section mapped onto the disk.

Cross-section topology: the four sides of the (j, k) square map to four 90° arcs of the
wall circle, the square's corners to the wall points at 45°, 135°, 225°, 315° (measured in
the y–z plane from +y). Side k = 0 is the lower arc (z < 0), k = nk−1 the upper one,
j = 0 the arc toward −y, j = nj−1 toward +y, so (ξ¹, ξ², ξ³) ≈ (x, y, z) and J > 0.
Wall nodes follow the same two-sided tanh distribution as the interior lines, so the
corner cells are nearly square and lines cluster toward every wall.

The axis is at y = z = 0; the wall radius is R = diameter/2.

Steps: (1) boundary arcs, (2) 2D TFI of the section, extruded along x as the start,
(3) 3D TTM solve, periodic along x, control functions φ₂(j), φ₃(k) that reproduce the
wall clustering (:func:`solver.grid.elliptic.control_from_distribution`), φ₁ = 0.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ellipj, ellipk

from solver import reference
from solver.grid.domain import PeriodicGrid
from solver.grid.elliptic import control_from_distribution, solve_elliptic
from solver.grid.tfi import beta_for_first_cell, tanh_two_sided, tfi_2d

#: Reference pipe (m, solver.reference: docs/model.md §5) and the default resolution (cells).
DIAMETER = reference.PIPE_DIAMETER
LENGTH = reference.PIPE_LENGTH
N_AXIAL = 48
N_CROSS = 32
#: First-cell height target at the wall, m: ≈ y+ 60 for the reference drive (u* ≈ 0.06
#: m/s), inside the log layer the wall functions assume.
FIRST_CELL = 1.0e-3
#: Share λ of the equal-angle wall distribution blended into the conformal one.
CORNER_BLEND = 0.01


#: Wall-normal stretch of the conformal square → disk map at the mid-side points:
#: |dw/dz| = √2 K(½) disk radii per unit side (Schwarz–Christoffel, z = ∫(1+w⁴)^(−½)dw/K(½)).
MID_SIDE_STRETCH = float(np.sqrt(2.0) * ellipk(0.5))


def section_distribution(n_cross: int, diameter: float = DIAMETER,
                         first_cell: float | None = FIRST_CELL,
                         beta: float | None = None) -> np.ndarray:
    """The parameters s_j (n_cross + 1,) used along both section directions.

    Give either ``first_cell`` (m: the wall-normal height of the first cell at the middle
    of each wall side, the widest part of the wall; the parameter interval is
    first_cell / (√2 K(½) R), the conformal map's stretch there) or ``beta`` (stretching
    strength held fixed under refinement, for convergence studies). ``first_cell=None``
    with ``beta=None`` gives uniform parameters.
    """
    n = n_cross + 1
    if beta is None:
        if first_cell is None:
            beta = 0.0
        else:
            beta = beta_for_first_cell(n, first_cell / (MID_SIDE_STRETCH * 0.5 * diameter))
    return tanh_two_sided(n, beta)


def conformal_offset(s: np.ndarray) -> np.ndarray:
    """Angle offsets (rad, in [−π/4, π/4]) of the wall points of one side under the
    conformal map of the square onto the disk, for side parameters ``s`` in [0, 1].

    The Schwarz–Christoffel map z = C ∫ (1 + w⁴)^(−1/2) dw of the disk onto the square
    gives, on one side, θ(s) = arcsin(sn((2s − 1) K(½) | ½) / √2) (Jacobi sn, parameter
    m = ½). A Laplace grid with this boundary correspondence is that conformal map, hence
    orthogonal; the control functions of :func:`pipe_control` keep it orthogonal under
    wall clustering (a conformal map of a stretched Cartesian lattice solves the same
    Poisson system exactly).
    """
    m = 0.5
    u = (2.0 * np.asarray(s, dtype=np.float64) - 1.0) * ellipk(m)
    sn = ellipj(u, m)[0]
    return np.arcsin(np.clip(sn / np.sqrt(2.0), -1.0, 1.0))


def wall_offsets(s: np.ndarray, corner_blend: float = CORNER_BLEND) -> np.ndarray:
    """Angle offsets of the wall nodes of one side: (1 − λ) conformal + λ equal-angle.

    The conformal correspondence has zero speed at the square's corners (θ − θ_c ∝ s²),
    which makes the corner Jacobian vanish; blending in λ of the equal-angle map keeps
    J > 0 and corner cells of size ≈ λ (π/2) R s₁ at the price of non-orthogonality within
    a few nodes of the four corner points.
    """
    lin = 0.5 * np.pi * (np.asarray(s, dtype=np.float64) - 0.5)
    return (1.0 - corner_blend) * conformal_offset(s) + corner_blend * lin


def section_boundary(s: np.ndarray, radius: float,
                     corner_blend: float = CORNER_BLEND) -> dict[str, np.ndarray]:
    """The four wall arcs of the section as TFI edges (see :func:`tfi_2d`).

    Parameters
    ----------
    s : (n,) wall-node parameters in [0, 1] along each side.
    radius : wall radius, m.
    corner_blend : λ of :func:`wall_offsets`.

    Returns
    -------
    dict of (n, 3) arrays with x = 0: keys "j0", "j1", "k0", "k1".
    """
    q = 0.5 * np.pi
    a = wall_offsets(s, corner_blend)

    def arc(theta: np.ndarray) -> np.ndarray:
        out = np.zeros((theta.size, 3))
        out[:, 1] = radius * np.cos(theta)
        out[:, 2] = radius * np.sin(theta)
        return out

    return {
        "k0": arc(3 * q + a),          # 225° → 315°, lower arc
        "k1": arc(q - a),              # 135° → 45°, upper arc
        "j0": arc(2 * q - a),          # 225° → 135°, −y arc
        "j1": arc(a),                  # −45° → 45°, +y arc
    }


def section_tfi(s: np.ndarray, radius: float, corner_blend: float = CORNER_BLEND) -> np.ndarray:
    """Algebraic (TFI) section, (n, n, 3) with x = 0, m."""
    return tfi_2d(section_boundary(s, radius, corner_blend), s, s)


def pipe_control(s: np.ndarray, n_planes: int) -> np.ndarray:
    """Control functions (n_planes, n, n, 3): φ₁ = 0, φ₂ = φ(s_j), φ₃ = φ(s_k)."""
    n = s.size
    f = control_from_distribution(s)
    phi = np.zeros((n_planes, n, n, 3))
    phi[..., 1] = f[None, :, None]
    phi[..., 2] = f[None, None, :]
    return phi


def make_pipe(diameter: float = DIAMETER, length: float = LENGTH, n_axial: int = N_AXIAL,
              n_cross: int = N_CROSS, first_cell: float | None = FIRST_CELL,
              beta: float | None = None, x0: float = 0.0, elliptic: bool = True,
              scheme: str = "spline", tol: float = 1e-10, omega: float = 1.0,
              max_iter: int = 20000) -> PeriodicGrid:
    """Straight circular pipe along x, periodic, axis at y = z = 0.

    Parameters
    ----------
    diameter, length : m. n_axial : axial cells (uniform spacing length/n_axial).
    n_cross : cells along each side of the square section (4 n_cross wall intervals).
    first_cell, beta : wall clustering (see :func:`section_distribution`).
    x0 : axial start, m.
    elliptic : relax the TFI grid by the TTM system (False: return TFI, for comparison).
    scheme, tol, omega, max_iter : passed to :func:`solve_elliptic`.

    Returns
    -------
    PeriodicGrid with nodes (n_axial + 1, n_cross + 1, n_cross + 1, 3); ``info`` holds
    the residual history under "residual" and the parameters.
    """
    radius = 0.5 * diameter
    s = section_distribution(n_cross, diameter, first_cell, beta)
    sec = section_tfi(s, radius)
    # A prism's TTM solution with φ₁ = 0 is the same in every plane (g^{1m} = 0 for
    # m ≠ 1 and x_{ξ¹ξ¹} = 0), and so is every SOR iterate; solving the 3D periodic system
    # on the minimum of 4 planes and extruding is therefore exact, not an approximation.
    # The reduced solve's axial spacing does not enter its solution (x_{ξ¹ξ¹} = 0 and
    # g^{1m} = 0), but g^{11} damps the point update; a long spacing removes that damping.
    n_solve = 4
    dx_solve = 10.0 * diameter
    xs = x0 + dx_solve * np.arange(n_solve)
    start = np.repeat(sec[None], n_solve, axis=0)
    start[..., 0] = xs[:, None, None]
    info: dict = {"diameter": diameter, "length": length, "n_axial": n_axial,
                  "n_cross": n_cross, "first_cell": first_cell, "s": s}
    if elliptic:
        res = solve_elliptic(start, pipe_control(s, n_solve), periodic=True,
                             period=np.array([dx_solve * n_solve, 0.0, 0.0]),
                             scheme=scheme, tol=tol,
                             omega=omega, max_iter=max_iter)
        if not np.isfinite(res.residual[0]):
            raise ValueError("the TFI start has folded cells (J <= 0): clustering too strong "
                             f"for n_cross={n_cross}; raise first_cell or lower beta")
        if not res.converged:
            raise RuntimeError(f"elliptic pipe solve did not converge: drop {res.drop:.2e} "
                               f"after {res.residual.size - 1} sweeps")
        sec = res.nodes[0]
        info["residual"] = res.residual
    planes = np.repeat(sec[None], n_axial, axis=0)
    planes[..., 0] = (x0 + length * np.arange(n_axial) / n_axial)[:, None, None]
    nodes = np.concatenate([planes, planes[:1] + np.array([length, 0.0, 0.0])], axis=0)
    return PeriodicGrid(np.ascontiguousarray(nodes), float(length), float(x0), info)
