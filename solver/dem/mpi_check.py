"""MPI entry for the decomposition checks (run with ``mpiexec -n N python -m ...``).

``equality``: a sheared bidisperse bed flowing down a tilted floor (:func:`flowing_bed`)
for ``--steps`` steps; the gathered state, the energy history and the rebuild and
crossing counts saved.
``crossing``: a drifting gas that crosses slab faces and the periodic seam for many steps;
the particle census (unique ids) is checked after every rebuild.
``restart``: checkpoint and restore of the flowing bed (:func:`restart`), the state saved.
"""

from __future__ import annotations

import argparse
import functools
import math

import numpy as np
from mpi4py import MPI

from solver.dem.contact import ContactModel, Species
from solver.dem.insertion import box_bed
from solver.dem.system import FIELDS, DemState, DemSystem, Domain
from solver.dem.walls import box_walls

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


def bed_system(comm, gravity=None, contact: ContactModel | None = None) -> DemSystem:
    """The flowing bed's system: periodic x over BED_LX, floor and side walls (2 mm faces).

    Default contact: k_n = 5000 N/m, e = 0.6, μ = 0.5; default gravity: tilted.
    """
    contact = contact or ContactModel(k_n=5000.0, restitution=0.6, friction=0.5)
    return DemSystem(MIX, contact, Domain(0.0, BED_LX, True),
                     walls=box_walls(BED_LX, BED_LY, None, 0.002),
                     gravity=tilted_gravity() if gravity is None else gravity, comm=comm)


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


def _shared_bed(comm) -> DemState:
    """:func:`flowing_bed`, made on rank 0 and broadcast (every rank needs all of it)."""
    if comm is None or comm.Get_size() == 1:
        return flowing_bed()
    state = flowing_bed() if comm.Get_rank() == 0 else None
    return comm.bcast(state, root=0)


def load_state(path: str) -> DemState:
    with np.load(path) as f:
        return DemState(float(f["time"]), int(f["step_count"]), {k: f[k] for k in FIELDS})


def save_state(state: DemState, path: str) -> None:
    np.savez(path, time=state.time, step_count=state.step_count, **state.fields)


def equality(steps: int, out: str, bed: str | None = None, every: int = 25) -> None:
    """Run the flowing bed ``steps`` steps on this communicator; rank 0 saves the result.

    Saved: the final gid, pos, vel, omega (gathered, by gid), the initial positions, the
    total and kinetic energy every ``every`` steps (J), the largest speed at the start and
    at the end (m/s), the rebuild count and the seam and slab-face crossings summed over
    the ranks. ``bed``: an npz of the start state (:func:`save_state`); made here if None.
    """
    comm = MPI.COMM_WORLD
    state = load_state(bed) if bed else _shared_bed(comm)
    system = bed_system(comm)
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
    a = ap.parse_args()
    if a.check == "restart":   # --steps n1 + n2, split in halves
        res = restart(MPI.COMM_WORLD, a.steps // 2, a.steps - a.steps // 2)
        if res is not None:
            np.savez(a.out, **{f"{how}/{k}": v for how, d in res.items() for k, v in d.items()})
        return
    if a.check == "equality":
        equality(a.steps, a.out, a.bed)
    else:
        crossing(a.steps, a.out)


if __name__ == "__main__":
    main()
