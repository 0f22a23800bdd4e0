"""From a validated case spec to a :class:`~solver.model.Model`: grid, walls, bed, phases.

The data flows one way: case spec → :func:`build_grid` → :func:`initial_bed` (rank 0, the
random part) → :func:`build_model` → the time loop. Every step here is deterministic given
the spec (the bed given its seed), so all ranks build the same grid and walls.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from solver.cases.schema import CaseSpec, to_contact, to_species

if TYPE_CHECKING:
    from solver.grid.domain import PeriodicGrid
    from solver.model import Model
    from solver.parallel.comm import Communicator


def build_grid(spec: CaseSpec) -> PeriodicGrid:
    """The pipe's boundary-fitted grid (``solver.grid.pipe.make_pipe``), axis y = z = 0.

    Raises ValueError (naming ``geometry``) when the grid cannot be generated, e.g. wall
    clustering too strong for the resolution.
    """
    from solver.grid.pipe import make_pipe

    g = spec.geometry
    try:
        return make_pipe(diameter=g.pipe_diameter, length=g.pipe_length, n_axial=g.n_axial,
                         n_cross=g.n_cross, first_cell=g.first_cell)
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"geometry: the grid cannot be generated: {exc}") from None


def initial_bed(spec: CaseSpec, grid: PeriodicGrid) -> tuple[np.ndarray, np.ndarray]:
    """A random non-overlapping bed (seed ``run.seed``) inside the grid's wall faces.

    Returns positions (n, 3) m and species indices (n,). The particles stay clear of the
    faceted wall (within its inscribed cylinder) and span the grid's periodic extent.
    Raises ValueError naming the species counts if the mix cannot be placed.
    """
    from solver.dem.insertion import pipe_bed
    from solver.grid.walls import inscribed_radius, periodic_extent

    x0, length = periodic_extent(grid)
    rng = np.random.default_rng(spec.run.seed)
    return pipe_bed(to_species(spec), [s.count for s in spec.species], inscribed_radius(grid),
                    length, rng, x0=x0)


def build_model(spec: CaseSpec, grid: PeriodicGrid, comm: Communicator | None = None
                ) -> Model:
    """The DEM model of a case: the grid's wall faces as walls, periodic along its extent.

    ``comm``: the mpi4py communicator of the ranks (None: one rank, no MPI). No particles
    yet: add the :func:`initial_bed` or restore a checkpoint. Raises ValueError for a
    set-up the DEM refuses (e.g. a slab thinner than the contact range).
    """
    from solver.dem.particles import ParticleBox
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.grid.walls import periodic_extent, wall_quads
    from solver.model import Model
    from solver.reference import GRAVITY

    x0, length = periodic_extent(grid)
    walls = WallMesh(*wall_quads(grid))
    system = DemSystem(to_species(spec), to_contact(spec), ParticleBox(x0, length, periodic=True),
                       walls=walls, gravity=(0.0, 0.0, -GRAVITY), dt=spec.run.dt, comm=comm)
    return Model(grid, walls, particles=system)


#: How the phases of a coupled model are laid out on the ranks (:func:`coupled_model`).
LAYOUTS = ("colocated", "concurrent")


def coupled_model(grid: PeriodicGrid, species: list, contact, *, fluid_config=None,
                  drive=None, gravity=(0.0, 0.0, -9.81), dem_dt: float | None = None,
                  coupling=None, comm: Communicator | None = None, walls: bool = True,
                  extra_walls=None, halo: int = 3, layout: str = "colocated") -> Model:
    """Particles and liquid on ``grid``, coupled, co-located rank by rank or concurrent.

    Parameters
    ----------
    grid : the pipe's periodic grid (one liquid block per rank along the axis).
    species, contact : the DEM's species (``solver.dem.contact.Species``) and contact law.
    fluid_config, drive : the liquid's ``FluidConfig`` and body force F(t) (m/s²).
    gravity : (3,) m/s²; dem_dt : the DEM step (s), default from the contact law.
    coupling : ``solver.coupling.coupled.CouplingConfig`` (default settings if None).
    comm : the ranks' mpi4py communicator, or None for one rank without MPI.
    walls : give the DEM the grid's wall faces.
    extra_walls : a ``WallMesh`` for the particles only (e.g. a column's floor), added.
    halo : the liquid's axial ghost layers.
    layout : "colocated": each rank's DEM slab covers the dual cells of the liquid node
        planes it owns (``solver.coupling.layout.colocated_box``). "concurrent": half the
        ranks hold the particles, half the liquid, advancing at the same time
        (``solver.cases.concurrent.concurrent_model``: lagged time coupling, an even
        number of ranks; the model then holds only this rank's phase).

    No particles yet: add them (on the ranks that hold them), then step.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if layout == "concurrent":
        from solver.cases.concurrent import concurrent_model

        return concurrent_model(grid, species, contact, fluid_config=fluid_config,
                                drive=drive, gravity=gravity, dem_dt=dem_dt,
                                coupling=coupling, comm=comm, walls=walls,
                                extra_walls=extra_walls, halo=halo)
    from solver.coupling.layout import colocated_box
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.fluid.geometry import from_periodic_grid
    from solver.fluid.solver import FluidSolver
    from solver.grid.walls import wall_quads
    from solver.model import Model
    from solver.parallel.halo import MPIAxialExchange, PeriodicExchange

    if comm is None or comm.Get_size() == 1:
        ex = PeriodicExchange(grid.n_axial, halo)
        counts = [grid.n_axial]
    else:
        ex = MPIAxialExchange(comm, grid.n_axial, halo)
        counts = ex.counts
    block = from_periodic_grid(grid, halo, ex.i_offset, ex.ni)
    liquid = FluidSolver(block, ex, fluid_config, drive)
    box, bounds = colocated_box(grid, counts)
    wall_mesh = WallMesh(*wall_quads(grid)) if walls else None
    if extra_walls is not None:
        wall_mesh = extra_walls if wall_mesh is None else WallMesh.merge(wall_mesh, extra_walls)
    dem = DemSystem(species, contact, box, walls=wall_mesh, gravity=gravity, dt=dem_dt,
                    comm=comm if comm is not None and comm.Get_size() > 1 else None,
                    slab_bounds=bounds)
    return Model(grid, wall_mesh, particles=dem, liquid=liquid, coupling=coupling)


def build_coupled_model(spec: CaseSpec, grid: PeriodicGrid, comm: Communicator | None = None,
                        layout: str = "colocated") -> Model:
    """The coupled model of an oscillating-flow case: liquid at rest, no particles yet.

    The liquid from ``[liquid]`` (k–ε with θ = 1, backward Euler, as its validation runs)
    under the drive of ``[drive]``, the coupling of ``[coupling]``, co-located on the
    ranks of ``comm`` (``layout`` as :func:`coupled_model`'s; "concurrent" runs the lagged
    time coupling). Under k–ε the liquid at rest starts with k = 1.5 (I U0)² and
    ε = C_μ^¾ k^1.5 / ℓ (I ``turbulence_intensity``, ℓ ``mixing_length``, default 0.07 D):
    the standard inlet estimate, which keeps the model from starting at k, ε → 0, where
    ν_t = C_μ k²/ε is undetermined (a start from 1e-8 blew up within T/4 in the reference
    bed).
    """
    from solver.cases.schema import DriveSection, LiquidSection, to_coupling
    from solver.fluid.solver import FluidConfig, oscillating_drive
    from solver.reference import GRAVITY

    liquid = spec.liquid or LiquidSection()
    drive = spec.drive or DriveSection()
    turbulent = liquid.turbulence == "k-epsilon"
    config = FluidConfig(nu=liquid.viscosity, rho=liquid.density,
                         turbulence=liquid.turbulence, theta=1.0 if turbulent else 0.5)
    coupling = to_coupling(spec)
    if layout == "concurrent":   # the phases run at once only with the lagged coupling
        import dataclasses

        coupling = dataclasses.replace(coupling, time_coupling="lagged")
    model = coupled_model(grid, to_species(spec), to_contact(spec), fluid_config=config,
                          drive=oscillating_drive(drive.u0, drive.period),
                          gravity=(0.0, 0.0, -GRAVITY), dem_dt=spec.run.dt,
                          coupling=coupling, comm=comm, layout=layout)
    if turbulent and model.liquid is not None:
        c = config.kepsilon
        k0 = max(1.5 * (liquid.turbulence_intensity * drive.u0) ** 2, c.k_min)
        length = liquid.mixing_length or 0.07 * spec.geometry.pipe_diameter
        model.liquid.k[:] = k0
        model.liquid.eps[:] = max(c.c_mu**0.75 * k0**1.5 / length, c.eps_min)
    return model
