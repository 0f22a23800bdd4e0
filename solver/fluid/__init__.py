"""The liquid phase: volume-averaged Navier-Stokes with k-epsilon turbulence.

Public API (see docs/fluid.md):

- :class:`FluidConfig`, :class:`FluidSolver` (state + ``step``), :class:`StepInfo`,
  :func:`uniform_drive`, :func:`oscillating_drive`;
- :class:`FluidGrid` and :func:`from_periodic_grid` (the fluid's view of a
  ``solver.grid`` block with an axial halo);
- :class:`PressureConfig`, :class:`PressureSolver`;
- :mod:`solver.fluid.analytic` (Poiseuille, Womersley, Blasius, Colebrook, log law).
"""

from .geometry import FluidGrid, from_periodic_grid
from .pressure import PressureConfig, PressureSolver
from .solver import FluidConfig, FluidSolver, StepInfo, oscillating_drive, uniform_drive

__all__ = [
    "FluidConfig",
    "FluidGrid",
    "FluidSolver",
    "PressureConfig",
    "PressureSolver",
    "StepInfo",
    "from_periodic_grid",
    "oscillating_drive",
    "uniform_drive",
]
