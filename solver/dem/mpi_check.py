"""MPI entry for the decomposition checks (run with ``mpiexec -n N python -m ...``).

``equality``: a mobile bidisperse bed under gravity, 500 steps, the gathered state saved.
``crossing``: a drifting gas that crosses slab faces and the periodic seam for many steps;
the particle census (unique ids) is checked after every rebuild.
``restart``: checkpoint and restore (:func:`restart`), the state saved.
"""

from __future__ import annotations

import argparse

import numpy as np
from mpi4py import MPI

from solver.dem.contact import ContactModel, Species
from solver.dem.insertion import box_bed
from solver.dem.system import DemSystem, Domain
from solver.dem.walls import box_walls

MIX = [Species(0.002, 2000.0, "S"), Species(0.003, 2000.0, "L")]
LX, LY = 0.09, 0.02


def _system(comm, gravity) -> DemSystem:
    contact = ContactModel(k_n=5000.0, restitution=0.6, friction=0.5)
    return DemSystem(MIX, contact, Domain(0.0, LX, True), walls=box_walls(LX, LY, None, 0.003),
                     gravity=gravity, comm=comm)


def equality(steps: int, out: str) -> None:
    comm = MPI.COMM_WORLD
    rng = np.random.default_rng(2024)
    pos, idx = box_bed(MIX, [300, 100], LX, LY, 0.012, rng)
    vel = rng.normal(0.0, 0.05, (len(pos), 3))
    system = _system(comm, (0.0, 0.0, -9.81))
    system.add_particles(pos, idx, vel=vel)
    system.run(steps)
    g = system.gather()
    if comm.Get_rank() == 0:
        np.savez(out, gid=g["gid"], pos=g["pos"], vel=g["vel"], omega=g["omega"],
                 rebuilds=system.rebuilds)


def restart(comm, n1: int, n2: int) -> dict[str, dict[str, np.ndarray]] | None:
    """The equality bed three ways, gathered on rank 0 (None elsewhere).

    ``straight``: n1 + n2 steps; ``restored``: n1 steps, the global state gathered and
    broadcast, restored into a fresh system, n2 steps; ``checkpointed``: n1 steps, the
    state taken (which schedules a rebuild) and discarded, n2 steps.
    """
    rng = np.random.default_rng(2024)
    pos, idx = box_bed(MIX, [300, 100], LX, LY, 0.012, rng)
    vel = rng.normal(0.0, 0.05, (len(pos), 3))
    out = {}
    for how in ("straight", "restored", "checkpointed"):
        system = _system(comm, (0.0, 0.0, -9.81))
        system.add_particles(pos, idx, vel=vel)
        if how == "straight":
            system.run(n1 + n2)
        else:
            system.run(n1)
            state = system.gather_state()
            if how == "restored":
                state = state if comm is None else comm.bcast(state, root=0)
                system = _system(comm, (0.0, 0.0, -9.81))
                system.restore(state)
            system.run(n2)
        g = system.gather()
        if g is not None:
            out[how] = {**g, "time": np.array(system.time), "step": np.array(system.step_count)}
    return out or None


def crossing(steps: int, out: str) -> None:
    comm = MPI.COMM_WORLD
    rng = np.random.default_rng(5)
    pos, idx = box_bed(MIX, [300, 100], LX, LY, LY, rng)
    vel = rng.normal(0.0, 0.1, (len(pos), 3))
    vel[:, 0] += 0.5            # drift along the axis: particles cross faces and the seam
    # a closed channel (floor, lid, side walls), periodic along x, no gravity
    contact = ContactModel(k_n=5000.0, restitution=0.9, friction=0.3)
    system = DemSystem(MIX, contact, Domain(0.0, LX, True), walls=box_walls(LX, LY, LY, 0.004),
                       gravity=(0.0, 0.0, 0.0), comm=comm)
    system.add_particles(pos, idx, vel=vel)
    n = len(pos)
    worst = seam = face = 0
    every = 100
    first = system.gather()
    last_x = None if first is None else first["pos"][:, 0].copy()
    width = LX / comm.Get_size()
    for _ in range(steps // every):
        system.run(every)
        g = system.gather()
        if comm.Get_rank() == 0:
            ids = np.unique(g["gid"])
            worst = max(worst, abs(len(g["gid"]) - n), n - len(ids))
            x = g["pos"][:, 0]
            # positions are wrapped at rebuilds: a jump of over half the length is the seam
            seam += int(np.sum(np.abs(x - last_x) > 0.5 * LX))
            face += int(np.sum(np.floor(np.mod(x, LX) / width)
                               != np.floor(np.mod(last_x, LX) / width)))
            last_x = x
    if comm.Get_rank() == 0:
        np.savez(out, worst_count_error=worst, seam_crossings=seam, face_crossings=face)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("check", choices=["equality", "crossing", "restart"])
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if a.check == "restart":   # --steps n1 + n2, split in halves
        res = restart(MPI.COMM_WORLD, a.steps // 2, a.steps - a.steps // 2)
        if res is not None:
            np.savez(a.out, **{f"{how}/{k}": v for how, d in res.items() for k, v in d.items()})
        return
    (equality if a.check == "equality" else crossing)(a.steps, a.out)


if __name__ == "__main__":
    main()
