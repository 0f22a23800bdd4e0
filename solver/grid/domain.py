"""The global periodic lattice of a duct: one structured grid closed along ξ¹.

Convention (shared by every consumer of :mod:`solver.grid`): x is axial and periodic,
y horizontal transverse, z vertical up, SI units. ``nodes`` has shape
(n_axial + 1, nj, nk, 3), float64, C-contiguous; the last plane is the first one
shifted by ``length`` along x, so the lattice spans one period x0 … x0 + length and every
cell (i, j, k), 0 <= i < n_axial, has all eight corners stored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PeriodicGrid:
    """A duct grid periodic along x.

    Attributes
    ----------
    nodes : (n_axial + 1, nj, nk, 3) node coordinates, m; nodes[-1] = nodes[0] + (L, 0, 0).
    length : period L along x, m.
    x0 : axial start of the period, m (nominal: the seam plane of the wall nodes).
    info : generation diagnostics (elliptic residual history, parameters).
    """

    nodes: np.ndarray
    length: float
    x0: float = 0.0
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def n_axial(self) -> int:
        """Number of axial cells (= distinct node planes)."""
        return self.nodes.shape[0] - 1

    @property
    def shape(self) -> tuple[int, int, int]:
        """Node lattice shape (ni, nj, nk)."""
        return tuple(self.nodes.shape[:3])  # type: ignore[return-value]

    @property
    def period(self) -> np.ndarray:
        """(3,) translation over one period, m."""
        return np.array([self.length, 0.0, 0.0])

    def extended(self, width: int) -> np.ndarray:
        """Nodes with ``width`` periodic halo planes on both axial ends.

        Returns
        -------
        (n_axial + 1 + 2 width, nj, nk, 3) float64; entry [width + i] is node plane i.
        """
        n = self.n_axial
        idx = np.arange(-width, n + 1 + width)
        wraps = np.floor_divide(idx, n)
        base = self.nodes[idx - wraps * n]
        out = base + wraps[:, None, None, None] * self.period
        return np.ascontiguousarray(out)
