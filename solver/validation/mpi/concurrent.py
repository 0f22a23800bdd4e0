"""MPI entry of the phase-concurrent layout's checks (``mpiexec -n N python -m ...``).

``run OUT.npz --steps N [--layout L] [--time-coupling T]``: the coupled check bed
(:func:`solver.validation.coupling.bed_model`) for N liquid steps in layout L
("concurrent" by default, lagged; "colocated" with T "sequential" or "lagged"); the
particles (by global id, and their start positions) and the liquid's velocity and
pressure saved by world rank 0.
``restart OUT.npz --steps N --at K``: the concurrent check bed checkpointed in memory at
step K (``Model.state``, the particles broadcast to every rank as a restart from a file
would give them) and continued, against a fresh model restored from that checkpoint;
both end states saved (keys ``a_*`` straight, ``b_*`` resumed).

With one rank (``comm`` None) both run in process on the co-located layout: the serial
reference.
"""

from __future__ import annotations

import argparse

import numpy as np

from solver.parallel.halo import world_comm


def _liquid_root(comm) -> int:
    """World rank of liquid rank 0 in the concurrent layout (the second half's first)."""
    return 0 if comm is None else comm.Get_size() // 2


def result(model, comm) -> dict[str, np.ndarray] | None:
    """Particles and liquid of ``model`` gathered on world rank 0 (collective); None else.

    Keys: ``particle_<gid, species, radius, pos, vel, omega, force>`` (sorted by gid),
    ``liquid_u`` (n_axial, nj, nk, 3) m/s, ``liquid_p`` (n_axial, nj, nk) Pa, ``time``,
    and ``rank_clock`` (ranks, 3): every rank's model time (s), step count and
    particle count, as the model answers on that rank.
    """
    rank = 0 if comm is None else comm.Get_rank()
    liquid = None
    if model.liquid is not None:
        lq = model.liquid
        own = lq.g.owned
        liquid = {"u": lq.ex.gather(np.ascontiguousarray(np.moveaxis(lq.u[:, own], 0, -1))),
                  "p": lq.ex.gather(np.ascontiguousarray(lq.p[own]))}
    parts = None if model.particles is None else model.particles.gather()
    root = _liquid_root(comm)
    if model.coupling is not None and model.coupling.phases_split and root != 0:
        # the liquid lives on other ranks than rank 0: its liquid rank 0 sends it over
        if rank == root:
            comm.send(liquid, dest=0, tag=41)
        elif rank == 0:
            liquid = comm.recv(source=root, tag=41)
    clock = [model.time, model.step_count, model.n_particles]
    clocks = [clock] if comm is None else comm.gather(clock, root=0)
    if rank != 0:
        return None
    out = {f"particle_{k}": v for k, v in parts.items()}
    out.update({f"liquid_{k}": v for k, v in liquid.items()})
    out["time"] = np.array(clock[0])
    out["rank_clock"] = np.array(clocks, dtype=float)
    return out


def run(comm, out: str, steps: int, layout: str = "concurrent",
        time_coupling: str = "lagged") -> None:
    from solver.validation.coupling import bed_model

    model = bed_model(comm, layout=layout, time_coupling=time_coupling)
    start = None if model.particles is None else model.particles.gather()
    model.advance(steps)
    res = result(model, comm)
    if res is not None:
        np.savez(out, particle_pos0=start["pos"], **res)


def restart(comm, out: str, steps: int, at: int) -> None:
    from solver.validation.coupling import bed_model

    layout = "colocated" if comm is None else "concurrent"
    model = bed_model(comm, layout=layout, time_coupling="lagged")
    model.advance(at)
    state = model.state()
    if comm is not None:     # gathered on world rank 0 (a particle rank); given to all
        state.particles = comm.bcast(state.particles, root=0)
    model.advance(steps - at)
    straight = result(model, comm)
    resumed = bed_model(comm, layout=layout, time_coupling="lagged")
    resumed.restore(state)
    resumed.advance(steps - at)
    again = result(resumed, comm)
    if straight is not None:
        np.savez(out, **{f"a_{k}": v for k, v in straight.items()},
                 **{f"b_{k}": v for k, v in again.items()})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m solver.validation.mpi.concurrent")
    ap.add_argument("mode", choices=("run", "restart"))
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--at", type=int, default=10)
    ap.add_argument("--layout", choices=("colocated", "concurrent"), default="concurrent")
    ap.add_argument("--time-coupling", choices=("sequential", "lagged"), default="lagged")
    args = ap.parse_args(argv)
    comm = world_comm()
    if args.mode == "run":
        run(comm, args.out, args.steps, args.layout, args.time_coupling)
    else:
        restart(comm, args.out, args.steps, args.at)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
