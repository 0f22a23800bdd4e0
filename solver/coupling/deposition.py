"""Particles → liquid: solid volume and momentum source at the liquid's nodes.

The liquid is vertex-centred (node n owns the dual cell of volume V_n, a half or a quarter
cell on the walls), so what the particles give it lives at nodes. The grains (2–3 mm) are
as large as the cells, so each particle is spread over a smoothing kernel a few diameters
wide rather than into its own cell:

    w_pn = V_n exp(−|x_n − x_p|² / b²) / Σ_m V_m exp(−|x_m − x_p|² / b²),  |x_n − x_p| < 2b,

the Green's function of SediFoam's and CFDEM's diffusion smoothing (pseudo-time b²/4, so
a Gaussian of standard deviation b/√2), evaluated directly and normalised per particle.
The V_n factor makes the spread *density* the Gaussian on a stretched grid; the
normalisation over the nodes inside the pipe makes the kernel reflect at the wall.
Because Σ_n w_pn = 1 for every particle,

    Σ_n C_n V_n = Σ_p V_p   and   Σ_n R_n V_n = Σ_p F_p      (to round-off)

with C_n V_n = Σ_p w_pn V_p and R_n V_n = Σ_p w_pn F_p. Nodes within reach of another
rank's block are deposited into a wider halo and summed into their owners by the
exchanger's ``accumulate``. The wall nodes are Dirichlet rows of the momentum equation,
so a force deposited there would vanish: it is moved onto the adjacent interior node
(corners diagonally) before R is formed; solid volume stays where it was deposited
(the wall nodes' Φ enters the pressure operator's face averages).

Grid assumption (checked): a prism with flat, equally spaced axial node planes and the
same section in every plane, as the pipe grids are; then the kernel's section part is a
precomputed list of section nodes per section cell.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from solver.fluid.geometry import FluidGrid
    from solver.grid.domain import PeriodicGrid
    from solver.parallel.halo import HaloExchange

#: The kernel is cut at this many bandwidths (the Gaussian is e^-4 = 1.8% of its peak there).
KERNEL_CUTOFF = 2.0


def section_candidates(section: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """For each section cell, the section nodes a particle in it can reach.

    Parameters
    ----------
    section : (nj, nk, 2) node (y, z) of one axial plane, m.
    reach : kernel cut-off radius, m.

    Returns
    -------
    start (ncell + 1,), nodes (m,) int64: CSR lists of flat node indices j·nk + k of the
    nodes within ``reach`` of some point of cell (cj, ck) (flat cj·(nk−1) + ck), found
    as the nodes within ``reach`` plus the cell's circumradius of its centroid.
    """
    nj, nk, _ = section.shape
    flat = section.reshape(-1, 2)
    starts = [0]
    lists = []
    for cj in range(nj - 1):
        for ck in range(nk - 1):
            corners = section[cj:cj + 2, ck:ck + 2].reshape(-1, 2)
            centre = corners.mean(axis=0)
            radius = np.sqrt(((corners - centre) ** 2).sum(axis=1)).max()
            d = np.sqrt(((flat - centre) ** 2).sum(axis=1))
            near = np.nonzero(d <= reach + radius)[0]
            lists.append(near)
            starts.append(starts[-1] + len(near))
    return np.array(starts, dtype=np.int64), np.concatenate(lists).astype(np.int64)


@njit(cache=True)
def _local_plane(g: int, n_global: int, i_offset: int, ni: int, halo: int) -> int:
    """Buffer index of global node plane g (any integer), or −1 if out of the buffer."""
    rel = (g - i_offset) % n_global
    if rel >= ni + halo:
        rel -= n_global
    if rel < -halo or rel >= ni + halo:
        return -1
    return rel + halo


@njit(cache=True)
def spread(pos: np.ndarray, volume: np.ndarray, force: np.ndarray, cells: np.ndarray,
           plane_x: np.ndarray, period: float, section: np.ndarray,
           section_volume: np.ndarray, cand_start: np.ndarray, cand_nodes: np.ndarray,
           bandwidth: float, window: int, i_offset: int, ni: int, halo: int,
           solid: np.ndarray, source: np.ndarray) -> int:
    """Add every particle's kernel-weighted volume and force into node buffers.

    Parameters
    ----------
    pos : (n, 3) particle centres, m (any x; periodic along x).
    volume : (n,) particle volumes V_p, m³.
    force : (n, 3) force to deposit per particle, N.
    cells : (n, 3) global containing cells (i, j, k) of the positions.
    plane_x : (n_global,) x of the axial node planes, m; period : L, m.
    section : (nj, nk, 2) node (y, z); section_volume : (nj, nk) dual volumes V_n, m³.
    cand_start, cand_nodes : :func:`section_candidates`.
    bandwidth : b, m; window : axial node planes searched on each side of the cell.
    i_offset, ni, halo : the buffer's first owned global plane, owned planes, ghost planes.
    solid : (ni + 2 halo, nj, nk) out, += Σ w V_p (m³).
    source : (3, ni + 2 halo, nj, nk) out, += Σ w F (N).

    The Gaussian is separable, exp(−r²/b²) = exp(−Δx²/b²) exp(−Δs²/b²) (Δs in the
    section), so each particle evaluates one exponential per axial plane and one per
    section candidate, and the node weights are their products (inside the cut).

    Returns the number of particles whose kernel left the buffer (0 when the halo is
    wide enough; the caller raises otherwise).
    """
    n_global = plane_x.shape[0]
    nk = section.shape[1]
    cut = KERNEL_CUTOFF * bandwidth
    cut2 = cut * cut
    inv_b2 = 1.0 / (bandwidth * bandwidth)
    lost = 0
    n_planes = 2 * window + 2
    ax_w = np.empty(n_planes)
    ax_d2 = np.empty(n_planes)
    ax_l = np.empty(n_planes, dtype=np.int64)
    max_cand = 0
    for c in range(cand_start.shape[0] - 1):
        max_cand = max(max_cand, cand_start[c + 1] - cand_start[c])
    sec_w = np.empty(max_cand)
    sec_d2 = np.empty(max_cand)
    for p in range(pos.shape[0]):
        ci, cj, ck = cells[p, 0], cells[p, 1], cells[p, 2]
        # the particle's x brought into the period around its cell
        xc = plane_x[ci] + 0.5 * (plane_x[(ci + 1) % n_global] - plane_x[ci]
                                  + (period if ci == n_global - 1 else 0.0))
        xp = pos[p, 0] - period * math.floor((pos[p, 0] - xc) / period + 0.5)
        yp, zp = pos[p, 1], pos[p, 2]
        c = cj * (nk - 1) + ck
        q0, q1 = cand_start[c], cand_start[c + 1]
        for a in range(n_planes):
            g = ci - window + a
            wraps = g // n_global
            dx = plane_x[g - wraps * n_global] + wraps * period - xp
            ax_d2[a] = dx * dx
            ax_w[a] = math.exp(-dx * dx * inv_b2) if dx * dx < cut2 else 0.0
            ax_l[a] = _local_plane(g, n_global, i_offset, ni, halo)
        for q in range(q0, q1):
            node = cand_nodes[q]
            j = node // nk
            k = node - j * nk
            dy = section[j, k, 0] - yp
            dz = section[j, k, 1] - zp
            d2 = dy * dy + dz * dz
            sec_d2[q - q0] = d2
            sec_w[q - q0] = section_volume[j, k] * math.exp(-d2 * inv_b2) if d2 < cut2 else 0.0
        total = 0.0
        for a in range(n_planes):
            if ax_w[a] == 0.0:
                continue
            for q in range(q1 - q0):
                if ax_d2[a] + sec_d2[q] < cut2:
                    total += ax_w[a] * sec_w[q]
        out_of_buffer = False
        vp = volume[p] / total
        fx, fy, fz = force[p, 0] / total, force[p, 1] / total, force[p, 2] / total
        for a in range(n_planes):
            if ax_w[a] == 0.0:
                continue
            lp = ax_l[a]
            if lp < 0:
                out_of_buffer = True
                continue
            for q in range(q1 - q0):
                if ax_d2[a] + sec_d2[q] >= cut2:
                    continue
                w = ax_w[a] * sec_w[q]
                node = cand_nodes[q0 + q]
                j = node // nk
                k = node - j * nk
                solid[lp, j, k] += w * vp
                source[0, lp, j, k] += w * fx
                source[1, lp, j, k] += w * fy
                source[2, lp, j, k] += w * fz
        if out_of_buffer:
            lost += 1
    return lost


def fold_walls(source: np.ndarray) -> None:
    """Move what sits on wall nodes onto the adjacent interior nodes, in place.

    ``source`` (..., nj, nk): the j walls fold onto j = 1 and nj − 2, then the k walls onto
    k = 1 and nk − 2, so a corner node's share reaches its diagonal interior neighbour.
    The total over the section is unchanged.
    """
    source[..., 1, :] += source[..., 0, :]
    source[..., -2, :] += source[..., -1, :]
    source[..., 0, :] = 0.0
    source[..., -1, :] = 0.0
    source[..., :, 1] += source[..., :, 0]
    source[..., :, -2] += source[..., :, -1]
    source[..., :, 0] = 0.0
    source[..., :, -1] = 0.0


class Deposition:
    """Particle → node spreading for one rank's liquid block.

    Parameters
    ----------
    grid : the whole periodic grid (nodes (n + 1, nj, nk, 3), m).
    block : this rank's liquid block (``solver.fluid.geometry.FluidGrid``).
    exchange : the liquid's halo exchanger; a copy with the kernel's reach as halo is made.
    bandwidth : kernel bandwidth b, m (Gaussian of standard deviation b/√2).
    """

    def __init__(self, grid: PeriodicGrid, block: FluidGrid, exchange: HaloExchange,
                 bandwidth: float):
        if not bandwidth > 0.0:
            raise ValueError(f"coupling.bandwidth must be > 0 m, got {bandwidth}")
        nodes = grid.nodes
        n = grid.n_axial
        plane_x = nodes[:n, :, :, 0]
        spread_x = np.ptp(plane_x.reshape(n, -1), axis=1).max()
        dx = np.diff(nodes[:, 0, 0, 0])
        section = nodes[0, :, :, 1:]
        scale = float(grid.length)
        if (spread_x > 1e-9 * scale or np.ptp(dx) > 1e-9 * scale
                or np.abs(nodes[:, :, :, 1:] - section[None]).max() > 1e-9 * scale):
            raise ValueError("the particle deposition needs a prismatic grid with flat, "
                             "equally spaced axial node planes (as the pipe grids have)")
        corners = np.stack([section[:-1, :-1], section[1:, :-1], section[:-1, 1:],
                            section[1:, 1:]])
        diag = np.sqrt(((corners[3] - corners[0]) ** 2).sum(-1).max() + dx.max() ** 2)
        diag = max(diag, np.sqrt(((corners[1] - corners[2]) ** 2).sum(-1).max()
                                 + dx.max() ** 2))
        self.reach = KERNEL_CUTOFF * bandwidth
        if self.reach < diag:
            raise ValueError(
                f"coupling.bandwidth {bandwidth:.3g} m is too small for this grid: the "
                f"kernel (cut at {KERNEL_CUTOFF:g} b) must reach every corner of a cell, "
                f"b >= {diag / KERNEL_CUTOFF:.3g} m")
        self.bandwidth = float(bandwidth)
        self.window = int(np.ceil(self.reach / dx.min()))
        self.block = block
        try:
            self.exchange = exchange.with_halo(self.window + 2)
        except ValueError:   # a rank's block is thinner than the kernel's reach
            raise ValueError(
                f"coupling.bandwidth: the kernel (cut at {KERNEL_CUTOFF:g} b = "
                f"{self.reach:.3g} m) reaches {self.window + 2} axial node planes beyond a "
                f"rank's block, more than the thinnest block has: use fewer ranks, more "
                f"axial cells (geometry.n_axial) or a smaller bandwidth") from None
        self.plane_x = np.ascontiguousarray(nodes[:n, 0, 0, 0])
        self.period = float(grid.length)
        self.section = np.ascontiguousarray(section)
        vol = block.volume[block.owned]
        if np.ptp(vol, axis=0).max() > 1e-9 * vol.max():
            raise ValueError("the particle deposition needs equal dual volumes along the axis")
        self.section_volume = np.ascontiguousarray(vol[0])
        self.cand_start, self.cand_nodes = section_candidates(self.section, self.reach)

    def deposit(self, pos: np.ndarray, volume: np.ndarray, force: np.ndarray,
                cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solid volume and force per owned node of this rank (collective).

        Parameters
        ----------
        pos, volume, force, cells : this rank's particles, see :func:`spread`.

        Returns
        -------
        solid (ni, nj, nk) Σ w V_p, m³, and source (3, ni, nj, nk) Σ w F, N, with the
        walls' force folded onto the interior.
        """
        ex = self.exchange
        h = ex.halo
        nj, nk = self.section.shape[:2]
        solid = np.zeros((ex.ni + 2 * h, nj, nk))
        source = np.zeros((3, ex.ni + 2 * h, nj, nk))
        lost = spread(np.ascontiguousarray(pos, dtype=float),
                      np.ascontiguousarray(volume, dtype=float),
                      np.ascontiguousarray(force, dtype=float),
                      np.ascontiguousarray(cells, dtype=np.int64), self.plane_x, self.period,
                      self.section, self.section_volume, self.cand_start, self.cand_nodes,
                      self.bandwidth, self.window, ex.i_offset, ex.ni, h, solid, source)
        if lost:
            raise RuntimeError(f"{lost} particle(s) are too far from this rank's liquid "
                               "block for the deposition halo: the DEM slabs and the "
                               "liquid blocks are not co-located")
        ex.accumulate(solid)
        ex.accumulate(source)
        owned = slice(h, h + ex.ni)
        source = np.ascontiguousarray(source[:, owned])
        fold_walls(source)
        return np.ascontiguousarray(solid[owned]), source
