"""The phase-concurrent coupled model: this rank's phase, its partner holding the other.

``coupled_model(..., layout="concurrent")`` (``solver.cases.setup``) comes here. The ranks
are split by ``solver.parallel.phases.PhaseLink``: the first half hold the particles, the
second half the liquid, both groups cut into the same axial blocks, so particle rank r
and liquid rank r cover the same node planes (the DEM slab over their dual cells, as in
the co-located layout). The scheme is in ``solver.coupling.concurrent``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from solver.grid.domain import PeriodicGrid
    from solver.model import Model
    from solver.parallel.comm import Communicator


def concurrent_model(grid: PeriodicGrid, species: list, contact, *, fluid_config=None,
                     drive=None, gravity=(0.0, 0.0, -9.81), dem_dt: float | None = None,
                     coupling=None, comm: Communicator | None = None, walls: bool = True,
                     extra_walls=None, halo: int = 3) -> Model:
    """This rank's part of a phase-concurrent coupled model.

    Parameters are those of ``solver.cases.setup.coupled_model``; ``comm`` must hold an
    even number of ranks >= 2, and ``coupling`` (default: ``CouplingConfig`` with the
    lagged time coupling) must have ``time_coupling="lagged"``.

    Returns a :class:`~solver.model.Model` whose ``particles`` (particle ranks) or
    ``liquid`` (liquid ranks) is this rank's phase, the other None. The DEM step, if
    not given, is the contact law's default, which the liquid ranks learn from the
    particle ranks (a collective). No particles yet: add them on the particle ranks.
    """
    from solver.coupling.concurrent import ConcurrentCoupling
    from solver.coupling.coupled import CouplingConfig
    from solver.coupling.layout import colocated_box
    from solver.coupling.sampling import N_FIELDS
    from solver.coupling.sides import LiquidSide, ParticleSide
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.fluid.geometry import from_periodic_grid
    from solver.fluid.solver import FluidConfig, FluidSolver
    from solver.grid.walls import wall_quads
    from solver.model import Model
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange
    from solver.parallel.phases import PARTICLES, PhaseLink

    if comm is None:
        raise ValueError("the concurrent layout needs a communicator of an even number of "
                         "ranks (one particle rank per liquid rank)")
    config = coupling if coupling is not None else CouplingConfig(time_coupling="lagged")
    link = PhaseLink(comm)
    # both groups split the axis as MPIAxialExchange does, so partners share a block
    if link.group is None:
        ex = PeriodicExchange(grid.n_axial, halo)
        counts = [grid.n_axial]
    else:
        ex = MPIAxialExchange(link.group, grid.n_axial, halo)
        counts = ex.counts
    block = from_periodic_grid(grid, halo, ex.i_offset, ex.ni)
    fluid_config = fluid_config or FluidConfig()
    drive = drive or (lambda t: np.zeros(3))
    timers = {"liquid": 0.0, "dem": 0.0, "coupling": 0.0}
    dem = liquid = wall_mesh = particle_side = liquid_side = None
    if link.role == PARTICLES:
        box, bounds = colocated_box(grid, counts)
        wall_mesh = WallMesh(*wall_quads(grid)) if walls else None
        if extra_walls is not None:
            wall_mesh = (extra_walls if wall_mesh is None
                         else WallMesh.merge(wall_mesh, extra_walls))
        dem = DemSystem(species, contact, box, walls=wall_mesh, gravity=gravity, dt=dem_dt,
                        comm=link.group, slab_bounds=bounds)
        particle_side = ParticleSide(grid, dem, block, ex, fluid_config.rho, fluid_config.nu,
                                     drive, config, timers)
    # the liquid step is n_sub DEM steps; the DEM's own step is known on its ranks
    dt = config.substeps * float(link.share_from_particles(None if dem is None else dem.dt))
    if link.role != PARTICLES:
        liquid = FluidSolver(block, ex, fluid_config, drive)
        liquid_side = LiquidSide(liquid, config, dt, timers)
    stepper = ConcurrentCoupling(link, config, dt, block.shape + (N_FIELDS,),
                                 particle_side=particle_side, liquid_side=liquid_side,
                                 timers=timers)
    return Model(grid, wall_mesh, particles=dem, liquid=liquid, stepper=stepper)
