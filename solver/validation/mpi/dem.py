"""MPI entry for the decomposition checks (run with ``mpiexec -n N python -m ...``).

``equality``: a sheared bidisperse bed flowing down a tilted floor (:func:`flowing_bed`)
for ``--steps`` steps; the gathered state, the energy history and the rebuild and
crossing counts saved.
``crossing``: a drifting gas that crosses slab faces and the periodic seam for many steps;
the particle census (unique ids) is checked after every rebuild.
``restart``: checkpoint and restore of the flowing bed (:func:`restart`), the state saved.

``--layout-cells K`` (equality, crossing): the slabs are not equal but co-located with the
liquid's dual cells on a K-cell axial lattice over the period (:func:`colocated_slabs`):
uneven when the rank count does not divide K, and the box starts half a cell before 0.
"""

from __future__ import annotations

import argparse

import numpy as np

from solver.coupling.layout import colocated_box, liquid_counts
from solver.dem.contact import ContactModel
from solver.dem.insertion import box_bed
from solver.dem.particles import DemState, ParticleBox
from solver.dem.system import DemSystem
from solver.dem.walls import box_walls
from solver.grid.domain import PeriodicGrid
from solver.parallel.halo import world_comm
from solver.validation.problems import (
    BED_LX,
    LX,
    LY,
    MIX,
    bed_system,
    flowing_bed,
    load_state,
)


def colocated_slabs(length: float, cells: int, ranks: int) -> np.ndarray:
    """(ranks + 1,) slab edges, m, at the dual-cell faces of a liquid on ``cells`` axial
    cells of a channel 0 <= x < ``length`` m, split over ``ranks`` as the liquid splits it.

    The channel's lattice is uniform along x with one cell across y and z (only its node
    planes matter); :func:`solver.coupling.layout.colocated_box` places the edges.
    """
    x = np.linspace(0.0, length, cells + 1)
    nodes = np.stack(np.meshgrid(x, [0.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1)
    grid = PeriodicGrid(np.ascontiguousarray(nodes), length)
    return colocated_box(grid, liquid_counts(grid, ranks))[1]


def _slab_bounds(comm, length: float, layout_cells: int) -> np.ndarray | None:
    """Co-located slab edges for ``layout_cells`` > 0, else None (equal slabs)."""
    if layout_cells <= 0:
        return None
    return colocated_slabs(length, layout_cells, 1 if comm is None else comm.Get_size())


def _shared_bed(comm) -> DemState:
    """:func:`flowing_bed`, made on rank 0 and broadcast (every rank needs all of it)."""
    from solver.parallel.decomposition import Decomposition

    ranks = Decomposition(comm)
    return ranks.bcast(flowing_bed() if ranks.is_root else None)


def equality(steps: int, out: str, bed: str | None = None, every: int = 25,
             layout_cells: int = 0) -> None:
    """Run the flowing bed ``steps`` steps on this communicator; rank 0 saves the result.

    Saved: the final gid, pos, vel, omega (gathered, by gid), the initial positions, the
    total and kinetic energy every ``every`` steps (J), the largest speed at the start and
    at the end (m/s), the rebuild count and the seam and slab-face crossings summed over
    the ranks, and whether the compiled two-rank loop stepped it. ``bed``: an npz of the
    start state (:func:`save_state`); made here if None.
    ``layout_cells`` > 0: co-located slabs (:func:`colocated_slabs`), else equal ones.
    """
    comm = world_comm()
    state = load_state(bed) if bed else _shared_bed(comm)
    system = bed_system(comm, slab_bounds=_slab_bounds(comm, BED_LX, layout_cells))
    system.restore(state)
    g0 = system.gather()
    system.run(1)
    e = system.energy()
    energies = [[1, e["total"], e["kinetic"]]]
    done = 1
    while done < steps:
        k = min(every, steps - done)
        system.run(k)
        done += k
        e = system.energy()
        energies.append([done, e["total"], e["kinetic"]])
    g = system.gather()
    seam = system.topo.sum(np.array([float(system.crossings["seam"])]))[0]
    face = system.topo.sum(np.array([float(system.crossings["slab_face"])]))[0]
    if comm.Get_rank() == 0:
        np.savez(out, gid=g["gid"], pos=g["pos"], vel=g["vel"], omega=g["omega"],
                 radius=g["radius"], pos0=g0["pos"], energy=np.array(energies),
                 speed0=np.linalg.norm(g0["vel"], axis=1).max(),
                 speed=np.linalg.norm(g["vel"], axis=1).max(), rebuilds=system.rebuilds,
                 compiled_loop=system.compiled_loop,
                 seam_crossings=int(seam), face_crossings=int(face))


def restart(comm, n1: int, n2: int) -> dict[str, dict[str, np.ndarray]] | None:
    """The flowing bed three ways, gathered on rank 0 (None elsewhere).

    ``straight``: n1 + n2 steps; ``restored``: n1 steps, the global state gathered and
    broadcast, restored into a fresh system, n2 steps; ``checkpointed``: n1 steps, the
    state taken (which schedules a rebuild) and discarded, n2 steps.
    """
    bed = _shared_bed(comm)
    out = {}
    for how in ("straight", "restored", "checkpointed"):
        system = bed_system(comm)
        system.restore(bed)
        if how == "straight":
            system.run(n1 + n2)
        else:
            system.run(n1)
            state = system.gather_state()
            if how == "restored":
                state = state if comm is None else comm.bcast(state, root=0)
                system = bed_system(comm)
                system.restore(state)
            system.run(n2)
        g = system.gather()
        if g is not None:
            out[how] = {**g, "time": np.array(system.time), "step": np.array(system.step_count),
                        "rebuilds": np.array(system.rebuilds),
                        "seam_crossings": np.array(system.crossings["seam"])}
    return out or None


def crossing(steps: int, out: str, layout_cells: int = 0) -> None:
    """A drifting gas for ``steps`` steps; rank 0 saves the worst census error.

    ``layout_cells`` > 0: co-located slabs (:func:`colocated_slabs`), else equal ones.
    """
    comm = world_comm()
    bounds = _slab_bounds(comm, LX, layout_cells)
    rng = np.random.default_rng(5)
    pos, idx = box_bed(MIX, [300, 100], LX, LY, LY, rng)
    vel = rng.normal(0.0, 0.1, (len(pos), 3))
    vel[:, 0] += 0.5            # drift along the axis: particles cross faces and the seam
    # a closed channel (floor, lid, side walls), periodic along x, no gravity
    contact = ContactModel(k_n=5000.0, restitution=0.9, friction=0.3)
    x0 = 0.0 if bounds is None else float(bounds[0])
    system = DemSystem(MIX, contact, ParticleBox(x0, LX, True), walls=box_walls(LX, LY, LY, 0.004),
                       gravity=(0.0, 0.0, 0.0), comm=comm, slab_bounds=bounds)
    system.add_particles(pos, idx, vel=vel)
    n = len(pos)
    worst = 0
    every = 100
    for _ in range(steps // every):
        system.run(every)
        g = system.gather()
        if comm.Get_rank() == 0:
            ids = np.unique(g["gid"])
            worst = max(worst, abs(len(g["gid"]) - n), n - len(ids))
    seam = system.topo.sum(np.array([float(system.crossings["seam"])]))[0]
    face = system.topo.sum(np.array([float(system.crossings["slab_face"])]))[0]
    if comm.Get_rank() == 0:
        np.savez(out, worst_count_error=worst, seam_crossings=int(seam),
                 face_crossings=int(face))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("check", choices=["equality", "crossing", "restart"])
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--bed", default=None, help="equality: start state (npz), else made here")
    ap.add_argument("--layout-cells", type=int, default=0,
                    help="equality, crossing: slabs co-located with a liquid of this many "
                         "axial cells (0: equal slabs)")
    a = ap.parse_args()
    if a.check == "restart":   # --steps n1 + n2, split in halves
        res = restart(world_comm(), a.steps // 2, a.steps - a.steps // 2)
        if res is not None:
            np.savez(a.out, **{f"{how}/{k}": v for how, d in res.items() for k, v in d.items()})
        return
    if a.check == "equality":
        equality(a.steps, a.out, a.bed, layout_cells=a.layout_cells)
    else:
        crossing(a.steps, a.out, layout_cells=a.layout_cells)


if __name__ == "__main__":
    main()
