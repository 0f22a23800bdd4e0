"""Validation cases of solver.grid (registered with solver.validation).

pipe-volume
    total volume of the default pipe grid against πR²L (0.2 %), observed order of the
    volume error under refinement at fixed stretching (2 ± 0.2), J > 0, elliptic residual
    drop (<= 1e-8) and wall orthogonality (<= 5° at every wall node except the four
    corner-derived points).
free-stream
    discrete divergence of a uniform field on the pipe and on the constricted duct,
    relative to the size of the flux differences it sums (<= 1e-12).
interface-interpolation
    bicubic interpolation of a smooth field across a non-matching face: observed order
    (>= 3) and exactness for a constant (1e-13 absolute for a value of 3.7).
point-location
    10⁵ random points located, compared cell by cell with brute force; interpolation of
    a linear field exact (1e-12 relative).
"""

from __future__ import annotations

import numpy as np

from solver.grid.interface import FaceInterpolator
from solver.grid.locate import brute_force_cells, interpolate_trilinear, locate
from solver.grid.metrics import cell_volumes, compute_metrics, divergence
from solver.grid.pipe import DIAMETER, LENGTH, make_pipe
from solver.grid.shapes import make_constriction
from solver.validation.registry import Measurement, validation_case


def wall_angle_deviation(section: np.ndarray) -> np.ndarray:
    """Deviation from 90° (deg) where the grid lines leave the wall, for all four walls.

    Returns (4, n−1): per wall the nodes 1 … n−1 between its two corner points; the
    tangent is the central difference along the wall, the line the second-order one-sided
    difference into the domain.
    """
    out = []
    for sec in (section, section[:, ::-1], section.transpose(1, 0, 2),
                section.transpose(1, 0, 2)[:, ::-1]):
        t = sec[2:, 0] - sec[:-2, 0]
        d = -1.5 * sec[1:-1, 0] + 2 * sec[1:-1, 1] - 0.5 * sec[1:-1, 2]
        c = np.einsum("ja,ja->j", t, d) / (np.linalg.norm(t, axis=1)
                                           * np.linalg.norm(d, axis=1))
        out.append(np.degrees(np.arcsin(np.clip(np.abs(c), 0, 1))))
    return np.array(out)


def normalised_divergence(metrics, u: np.ndarray) -> np.ndarray:
    """|div u| / (Σ_m |J ∂ξ^m/∂x · u| / J): round-off-relative divergence (dimensionless).

    The corner cells of the square-to-disk section are ~10³ times smaller than the mean
    cell, so the raw divergence of an exact-to-round-off scheme grows like 1/h there; its
    ratio to the size of the terms being cancelled is what double precision bounds."""
    flux = np.einsum("...ma,...a->...m", metrics.j_dxi_dx, u)
    scale = np.abs(flux).sum(axis=-1) / metrics.jacobian
    return np.abs(divergence(metrics, u)) / scale


@validation_case("pipe-volume", reduced={"refine": (6, 12, 24)}, refine=(8, 16, 32),
                 beta=0.9, n_cross=32)
def pipe_volume(refine: tuple[int, ...], beta: float, n_cross: int) -> list[Measurement]:
    """Pipe grid volume vs πR²L, its convergence order, J > 0, orthogonality, residual."""
    R = 0.5 * DIAMETER
    exact = np.pi * R**2 * LENGTH
    g = make_pipe(n_cross=n_cross, n_axial=4)
    vol = cell_volumes(g.nodes).sum()
    m = compute_metrics(g.extended(2), halo=2)
    res = g.info["residual"]
    dev = wall_angle_deviation(g.nodes[0])
    errs = [abs(cell_volumes(make_pipe(n_cross=n, n_axial=1, beta=beta).nodes).sum()
                / exact - 1) for n in refine]
    order = float(np.log2(errs[-2] / errs[-1]) / np.log2(refine[-1] / refine[-2]))
    p = {"n_cross": n_cross}
    return [
        Measurement("volume", float(vol), float(exact), 2e-3, params=p),
        Measurement("volume_order", order, 2.0, 0.1, params={"refine": list(refine),
                                                             "rel_errors": errs}),
        Measurement("jacobian_min", float(m.jacobian.min()), 0.0, 0.0, params=p,
                    passed_override=bool(m.jacobian.min() > 0)),
        Measurement("residual_drop", float(res[-1] / res[0]), 0.0, 1e-8, params=p,
                    absolute=True),
        Measurement("wall_angle_deg", float(dev.max()), 0.0, 5.0, absolute=True,
                    params={**p, "corner_neighbour_deg": float(max(dev[:, 0].max(),
                                                                   dev[:, -1].max()))}),
    ]


@validation_case("free-stream", reduced={"n_cross": 16, "n_axial": 12}, n_cross=32,
                 n_axial=48, depth=0.2)
def free_stream(n_cross: int, n_axial: int, depth: float) -> list[Measurement]:
    """Uniform flow has zero discrete divergence on the pipe and the constricted duct."""
    out = []
    u0 = np.array([1.0, 0.3, -0.7])
    grids = {"pipe": make_pipe(n_cross=n_cross, n_axial=n_axial),
             "constriction": make_constriction(depth=depth, n_cross=n_cross,
                                               n_axial=n_axial)}
    for name, g in grids.items():
        m = compute_metrics(g.extended(2), halo=2)
        u = np.broadcast_to(u0, m.jacobian.shape + (3,))
        rel = normalised_divergence(m, u)
        raw = np.abs(divergence(m, u))
        off_corner = np.ones(raw.shape[1:], dtype=bool)
        off_corner[0, 0] = off_corner[0, -1] = off_corner[-1, 0] = off_corner[-1, -1] = False
        out.append(Measurement(f"div_{name}", float(rel.max()), 0.0, 1e-12, absolute=True,
                               params={"n_cross": n_cross, "n_axial": n_axial,
                                       "raw_max_per_s": float(raw.max()),
                                       "raw_max_off_corner_lines_per_s":
                                           float(raw[:, off_corner].max()),
                                       "raw_median_per_s": float(np.median(raw))}))
    return out


def interface_field(p: np.ndarray) -> np.ndarray:
    return np.sin(60 * p[..., 1] + 0.3) * np.cos(45 * p[..., 2]) + 200 * p[..., 1] * p[..., 2]


@validation_case("interface-interpolation", reduced={"donor": (8, 16)}, donor=(8, 16, 32),
                 beta=0.9)
def interface_interpolation(donor: tuple[int, ...], beta: float) -> list[Measurement]:
    """Bicubic interpolation across a non-matching face: order >= 3, constants exact."""
    errs = []
    const_err = 0.0
    for nd in donor:
        nr = nd * 3 // 2 + 1                      # a receiver lattice that never matches
        d = make_pipe(n_cross=nd, n_axial=1, beta=beta).nodes[-1]
        r = make_pipe(n_cross=nr, n_axial=1, beta=beta).nodes[0]
        r = r + np.array([d[0, 0, 0] - r[0, 0, 0], 0, 0])   # same plane
        fi = FaceInterpolator(d, r)
        errs.append(float(np.abs(fi(interface_field(d)) - interface_field(r)).max()))
        const_err = max(const_err, float(np.abs(fi(np.full(d.shape[:2], 3.7)) - 3.7).max()))
    order = float(np.log(errs[-2] / errs[-1]) / np.log(donor[-1] / donor[-2]))
    return [
        Measurement("order", order, 3.0, 0.0, params={"donor": list(donor), "errors": errs},
                    passed_override=order >= 3.0),
        Measurement("constant", const_err, 0.0, 1e-13, absolute=True),
    ]


@validation_case("point-location", reduced={"n_cross": 8, "n_axial": 12},
                 n_points=100_000, n_cross=16, n_axial=24, seed=0)
def point_location(n_points: int, n_cross: int, n_axial: int,
                   seed: int) -> list[Measurement]:
    """Located cells equal brute force for random points; linear fields exact."""
    g = make_pipe(n_cross=n_cross, n_axial=n_axial, beta=0.9)
    rng = np.random.default_rng(seed)
    R = 0.5 * DIAMETER
    r = R * np.sqrt(rng.random(n_points))
    th = 2 * np.pi * rng.random(n_points)
    # x over three periods: the periodic wrap is exercised too
    pts = np.c_[rng.uniform(-g.length, 2 * g.length, n_points), r * np.cos(th),
                r * np.sin(th)]
    cells, xi, status = locate(g.nodes, pts, period=g.length)
    wrapped = pts.copy()
    wrapped[:, 0] -= g.length * np.floor((wrapped[:, 0] - g.x0) / g.length)
    ref = brute_force_cells(g.nodes, wrapped)
    inside = status == 0
    agree_inside = inside == (ref[:, 0] >= 0)
    # a point on a shared face belongs to both cells; accept either
    on_face = np.any((xi < 1e-9) | (xi > 1 - 1e-9), axis=1)
    same = np.all(cells == ref, axis=1) | on_face | ~inside
    A = np.array([[1.0, 2.0, 3.0], [0.5, -1.0, 2.0], [3.0, 0.0, -2.0]])
    f = np.ascontiguousarray(g.nodes @ A.T)
    val = np.empty((n_points, 3))
    interpolate_trilinear(f, cells, xi, val)
    exact = wrapped @ A.T
    lin_err = float(np.abs(val[inside] - exact[inside]).max() / np.abs(exact).max())
    p = {"n_points": n_points, "n_cross": n_cross, "n_axial": n_axial,
         "outside": int((~inside).sum()), "not_converged": int((status == -2).sum())}
    return [
        Measurement("cell_mismatches", float((~same).sum() + (~agree_inside).sum()), 0.0, 0.0,
                    absolute=True, params=p),
        Measurement("linear_field_error", lin_err, 0.0, 1e-12, absolute=True, params=p),
    ]
