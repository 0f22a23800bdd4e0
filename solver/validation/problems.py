"""The problems the validation cases, MPI checks and tests share, set up in one place.

DEM: the bidisperse test mix, the flowing bed of the decomposition and restart checks
(a settled bed sheared on a tilted floor, periodic along x), state files. Liquid: the
reference pipe as one fluid block, Simpson section weights, the moving low-Phi blob.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from solver import reference
from solver.dem.contact import ContactModel, Species
from solver.dem.insertion import box_bed
from solver.dem.particles import FIELDS, DemState, ParticleBox
from solver.dem.system import DemSystem
from solver.dem.walls import box_walls
from solver.fluid.geometry import FluidGrid, from_periodic_grid
from solver.fluid.solver import FluidConfig, FluidSolver

# --------------------------------------------------------------------------- particles
MIX = [Species(0.002, 2000.0, "S"), Species(0.003, 2000.0, "L")]
LX, LY = 0.09, 0.02            # the crossing check's channel (m)

# The flowing bed: 300 S + 100 L in a periodic channel 40 mm long and 10 mm wide (a bed
# about 12 mm deep, so that on 4 ranks every slab is 10 mm, 2.9 contact ranges, wide).
BED_COUNTS = [300, 100]
BED_LX, BED_LY = 0.04, 0.01
TILT_DEG = 20.0                # floor inclination: gravity has an axial component
SHEAR = 0.5                    # m/s: initial v_x = SHEAR z / (bed top)


def tilted_gravity(theta_deg: float = TILT_DEG) -> tuple[float, float, float]:
    """(3,) m/s², 9.81 m/s² tilted by theta along +x (a chute inclined at theta)."""
    th = math.radians(theta_deg)
    return (9.81 * math.sin(th), 0.0, -9.81 * math.cos(th))


def bed_system(comm, gravity=None, contact: ContactModel | None = None,
               slab_bounds: np.ndarray | None = None) -> DemSystem:
    """The flowing bed's system: periodic x over BED_LX, floor and side walls (2 mm faces).

    Default contact: k_n = 5000 N/m, e = 0.6, μ = 0.5; default gravity: tilted.
    ``slab_bounds``: (N + 1,) slab edges, m, one period long; the box then starts at
    slab_bounds[0] (default: equal slabs from x = 0).
    """
    contact = contact or ContactModel(k_n=5000.0, restitution=0.6, friction=0.5)
    x0 = 0.0 if slab_bounds is None else float(slab_bounds[0])
    return DemSystem(MIX, contact, ParticleBox(x0, BED_LX, True),
                     walls=box_walls(BED_LX, BED_LY, None, 0.002),
                     gravity=tilted_gravity() if gravity is None else gravity, comm=comm,
                     slab_bounds=slab_bounds)


@functools.lru_cache(maxsize=1)
def flowing_bed() -> DemState:
    """A settled bed set in shear: the start of the decomposition and restart checks.

    Inserted without overlap (periodic images included) into the lower 30 mm, thrown
    down at 0.3 m/s and settled on one rank for 8000 steps (37 ms) with e = 0.3 under
    plain gravity, which leaves a dense bed with enduring contacts and their tangential
    springs; then every grain is given v_x = SHEAR z / z_top and no spin. Under the
    tilted gravity the bed then flows along x, through slab faces and the seam, and
    loses energy (no grain is launched). Serial and deterministic; about 1 s.
    """
    rng = np.random.default_rng(2024)
    pos, idx = box_bed(MIX, BED_COUNTS, BED_LX, BED_LY, 0.03, rng)
    vel = np.zeros_like(pos)
    vel[:, 2] = -0.3
    prep = bed_system(None, gravity=(0.0, 0.0, -9.81),
                      contact=ContactModel(k_n=5000.0, restitution=0.3, friction=0.5))
    prep.add_particles(pos, idx, vel=vel)
    prep.run(8000)
    state = prep.state()
    f = state.fields
    v = np.zeros_like(f["vel"])
    v[:, 0] = SHEAR * f["pos"][:, 2] / f["pos"][:, 2].max()
    for k in ("vel", "vel_c"):
        f[k] = v.copy()
    for k in ("omega", "omega_c"):
        f[k] = np.zeros_like(v)
    return DemState(0.0, 0, f)


def load_state(path: str) -> DemState:
    with np.load(path) as f:
        return DemState(float(f["time"]), int(f["step_count"]), {k: f[k] for k in FIELDS})


def save_state(state: DemState, path: str) -> None:
    np.savez(path, time=state.time, step_count=state.step_count, **state.fields)


# --------------------------------------------------------------------------- liquid
RADIUS = 0.5 * reference.PIPE_DIAMETER
#: Wall clustering of the validation grids (tanh strength held fixed under refinement,
#: so a refinement study refines a fixed mapping; ~1.2 gives the reference 1 mm first
#: cell at 24 section cells).
BETA = 1.2


def pipe_grid(n_cross: int, n_axial: int, length: float = reference.PIPE_LENGTH,
              first_cell: float | None = None, beta: float | None = None,
              halo: int = 3) -> FluidGrid:
    """Single-block fluid view of the reference pipe grid of the grid package.

    ``first_cell`` [m] or ``beta`` (tanh stretching held fixed under refinement) set the
    wall clustering, see ``solver.grid.pipe.section_distribution``.
    """
    from solver.grid.pipe import make_pipe

    pg = make_pipe(diameter=2 * RADIUS, length=length, n_axial=n_axial, n_cross=n_cross,
                   first_cell=first_cell, beta=beta)
    return from_periodic_grid(pg, halo)


def single_block(grid: FluidGrid, config: FluidConfig, drive) -> FluidSolver:
    from solver.parallel.halo import PeriodicExchange

    return FluidSolver(grid, PeriodicExchange(grid.ni, grid.halo), config, drive)


def section_weights(grid: FluidGrid) -> np.ndarray:
    """Simpson weights in computational space times the conservative area Jacobian.

    ``(nj, nk)`` quadrature weights [m^2] of the first owned cross-section (the pipe is a
    prism). Simpson along each section direction (n_cross even) removes the O(h^2) error
    of the trapezoidal rule for the smooth velocity profile; the remaining error is that
    of the polygonal wall (``J dxi/dx`` of the grid package sums to the polygon area).
    """
    nj, nk = grid.shape[1:]
    if (nj - 1) % 2 or (nk - 1) % 2:
        raise ValueError("Simpson weights need an even number of section cells")

    def simpson(n):
        w = np.ones(n)
        w[1:-1:2] = 4.0
        w[2:-1:2] = 2.0
        return w / 3.0

    return simpson(nj)[:, None] * simpson(nk)[None, :] * grid.s_x[0, 0, grid.halo]


def blob_liquid_fraction(grid: FluidGrid, t: float, speed: float, length: float,
             depth: float = 0.6, sigma_x: float = 0.012, sigma_r: float = 0.008,
             centre: tuple[float, float, float] = (0.045, 0.0, -0.008)) -> np.ndarray:
    """Liquid fraction 1 - depth exp(-...) of a Gaussian blob moving along x at ``speed``.

    Periodic images along x are summed, so the field is smooth across the seam; the
    blob is resolved by > 3 axial cells per sigma, which makes the discrete total liquid
    volume constant to round-off as it translates (the aliasing error is ~exp(-2 pi^2 *
    (sigma_x / dx)^2)).
    """
    x, y, z = grid.x
    xc = centre[0] + speed * t
    g = np.zeros_like(x)
    for img in (-2, -1, 0, 1, 2):
        g += np.exp(-(((x - xc - img * length) / sigma_x) ** 2))
    g *= np.exp(-(((y - centre[1]) ** 2 + (z - centre[2]) ** 2) / sigma_r**2))
    return 1.0 - depth * g
