"""DEM throughput on two settled bidisperse benchmark beds in a box, and on the pipe.

    python benchmarks/dem.py --bed small --ranks 1

prints one JSON object: ``us_per_particle_step`` (median of --repeats runs; wall time of
the timed steps / (steps x particles), everything a step needs included), ``by_rank``
(each rank's grains, ghosts, pairs and µs a step by phase in the first run: the step
kernel, the ghost exchange with its wait for the other rank, rebuilds), ``ms_per_rebuild``
(one list rebuild of the settled bed, from 100 after the first run's timed steps) and the
parameters. With --ranks N > 1 the script relaunches itself under mpiexec.

Beds: ``small`` is 1,067 spheres of 2 mm and 533 of 3 mm, 2000 kg/m³, settled in a box
periodic along x over 90 mm, with flat walls at y = 0 and 50 mm, a floor at z = 0 and an
open top (bed top about 6.3 mm); ``large`` the same mix x100 in the box scaled by
100^(1/3) on every axis (417.743 x 232.079 mm). Each is read from ``<bed>_bed.csv.gz`` in
``--bench-dir`` (a comment line, then the columns id, species, diameter_m, density_kg_m3,
x_m, y_m, z_m); the walls are quad faces, ``--wall-face`` long. Their model: linear
spring-dashpot with tangential history, k_n = 5000 N/m, k_t = 2/7 k_n, μ = 0.5 for pairs
and walls, η_n = γ_n m* with γ_n = 6000 1/s, η_t = η_n / 2, gravity 9.81 m/s² along -z,
Δt = 1e-5 s, skin 0.5 mm; 2,000 warm-up then 20,000 timed steps (small), 200 then 500
(large). ``pipe`` is the reference case's settled mix (``solver/cases/oscillating_pipe.toml``:
its grid's own wall faces, its contact law and DEM step, buoyancy as an external force, the
bed from the settled-bed cache or settled now), stepped DEM only with the small bed's step
counts.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "bench"
BEDS = {  # box (m) and step counts of the beds (the docstring)
    "small": {"lx": 0.090, "ly": 0.050, "warmup": 2000, "timed": 20000},
    "large": {"lx": 0.417743, "ly": 0.232079, "warmup": 200, "timed": 500},
    "pipe": {"warmup": 2000, "timed": 20000},
}
PIPE_CASE = Path(__file__).resolve().parents[1] / "solver" / "cases" / "oscillating_pipe.toml"


def load_bed(name: str, bench_dir: Path) -> dict[str, np.ndarray]:
    path = bench_dir / f"{name}_bed.csv.gz"
    with gzip.open(path, "rt") as f:
        rows = [ln for ln in f if ln.strip() and not ln.startswith("#")]
    header = rows[0].strip().split(",")
    numeric = [k for k, h in enumerate(header) if h != "species"]   # species is a label
    data = np.loadtxt(rows[1:], delimiter=",", usecols=numeric)
    return {header[k]: data[:, c] for c, k in enumerate(numeric)}


def build_system(bed: str, bench_dir: Path, comm, wall_face: float):
    """The bed's DemSystem with its particles (collective over ``comm``)."""
    if bed == "pipe":
        return _pipe_system(comm)
    from solver.dem.contact import ContactModel, Species
    from solver.dem.particles import ParticleBox
    from solver.dem.system import DemSystem
    from solver.dem.walls import box_walls

    cfg = BEDS[bed]
    data = load_bed(bed, bench_dir)
    diam = np.unique(data["diameter_m"])
    dens = float(data["density_kg_m3"][0])
    species = [Species(float(d), dens) for d in diam]
    sp = np.searchsorted(diam, data["diameter_m"])
    contact = ContactModel(k_n=5000.0, k_t_ratio=2.0 / 7.0, restitution=None, gamma_n=6000.0,
                           eta_t_ratio=0.5, friction=0.5)
    walls = box_walls(cfg["lx"], cfg["ly"], None, wall_face)
    system = DemSystem(species, contact, ParticleBox(0.0, cfg["lx"], True), walls=walls,
                       gravity=(0.0, 0.0, -9.81), dt=1e-5, skin=0.0005, comm=comm)
    pos = np.stack([data["x_m"], data["y_m"], data["z_m"]], axis=1)
    system.add_particles(pos, sp, gid=data["id"].astype(np.int64))
    return system


def _pipe_system(comm):
    """The reference case's settled bed in its pipe, the grid's wall faces as walls."""
    from solver.cases.beds import settled_bed
    from solver.cases.schema import LiquidSection, load_case, to_contact, to_species
    from solver.cases.setup import build_grid
    from solver.dem.particles import ParticleBox
    from solver.dem.system import DemSystem
    from solver.dem.walls import WallMesh
    from solver.grid.walls import periodic_extent, wall_quads
    from solver.reference import GRAVITY

    spec = load_case(PIPE_CASE)
    grid = build_grid(spec)
    state, _ = settled_bed(spec, grid, comm)
    if comm is not None:
        state = comm.bcast(state, root=0)
    x0, length = periodic_extent(grid)
    species = to_species(spec)
    system = DemSystem(species, to_contact(spec), ParticleBox(x0, length, periodic=True),
                       walls=WallMesh(*wall_quads(grid)), gravity=(0.0, 0.0, -GRAVITY),
                       dt=spec.run.dt, comm=comm)
    system.restore(state)
    p = system.p
    n = p.n_own
    rho_f = (spec.liquid or LiquidSection()).density
    volume = np.array([np.pi / 6.0 * s.diameter**3 for s in species])
    p.ext_force[:n, 2] = rho_f * volume[p.species[:n]] * GRAVITY     # buoyancy, as settled
    return system


def run_once(bed: str, bench_dir: Path, comm, wall_face: float) -> dict:
    cfg = BEDS[bed]
    system = build_system(bed, bench_dir, comm, wall_face)
    system.run(cfg["warmup"])
    if comm is not None:
        comm.Barrier()
    rebuilds0 = system.rebuilds
    system.timers = dict.fromkeys(system.timers, 0.0)
    t0 = time.perf_counter()
    system.run(cfg["timed"])
    if comm is not None:
        comm.Barrier()
    wall = time.perf_counter() - t0
    n = system.n_particles
    p = system.p
    mine = {"n_own": int(p.n_own), "n_ghost": int(p.n_ghost),
            "pairs": int(system.nbr_start[p.n_own]),
            "us_per_step": {k: v / cfg["timed"] * 1e6 for k, v in system.timers.items()}}
    return {"wall_s": wall, "particles": n, "steps": cfg["timed"],
            "ranks": [mine] if comm is None else comm.gather(mine, root=0),
            "rebuilds": system.rebuilds - rebuilds0, "dt_s": system.dt, "skin_m": system.skin,
            "wall_triangles": system.walls.count,
            "profile_s": dict(system.timers),
            "wall_pass_us_per_particle_step": _wall_pass_cost(system),
            "ms_per_rebuild": _rebuild_cost(system, comm),
            "us_per_particle_step": wall / (cfg["timed"] * n) * 1e6}


def _rebuild_cost(system, comm, count: int = 100) -> float:
    """Wall time of one list rebuild (ms, collective: migration, ghosts, pair and wall
    lists), from ``count`` rebuilds after the timed steps; the bed does not move between
    them, so it is the rebuild's own cost, not that of the steps before it."""
    if comm is not None:
        comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(count):
        system.rebuild()
    if comm is not None:
        comm.Barrier()
    return (time.perf_counter() - t0) / count * 1e3


def _wall_pass_cost(system) -> float:
    """The wall-contact part of a step alone (µs per particle-step), from 200 extra calls."""
    from solver.dem import kernels as K

    p, w, t = system.p, system.walls, system.tables
    args = (p.n_own, p.pos, p.vel_c, p.omega_c, p.radius, p.species, p.force, p.torque,
            system.wall_plane_start, system.wall_plane, system.wall_start, system.wall_tri,
            w.points, w.normals, w.corner_vertex,
            w.edge_neighbour_dir, w.vertex_start, w.vertex_dir, p.slot_n.copy(),
            p.slot_hist.copy(), t.law, system.dt,
            system._scratch_f, system._scratch_i)
    force, torque = p.force.copy(), p.torque.copy()
    K.wall_pass(*args)   # the first call from Python loads the compiled code: not timed
    t0 = time.perf_counter()
    for _ in range(200):
        K.wall_pass(*args)
    cost = (time.perf_counter() - t0) / (200 * max(1, p.n_own)) * 1e6
    p.force[:], p.torque[:] = force, torque     # leave the state as it was
    return cost


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bed", choices=list(BEDS), default="small")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bench-dir", type=Path, default=BENCH_DIR)
    ap.add_argument("--wall-face", type=float, default=None,
                    help="wall quad size (m) of the box beds; default: half the box length, "
                         "since the bench walls are flat planes (the pipe uses its grid's)")
    ap.add_argument("--_worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.wall_face is None:
        a.wall_face = 0.5 * BEDS[a.bed].get("lx", 0.0)
    if a.ranks > 1 and not a._worker:
        from solver.parallel.launch import mpi_env, mpiexec_path

        cmd = [mpiexec_path(), "-n", str(a.ranks), sys.executable, __file__, "--bed", a.bed,
               "--ranks", str(a.ranks), "--repeats", str(a.repeats), "--bench-dir",
               str(a.bench_dir), "--wall-face", str(a.wall_face), "--_worker"]
        sys.exit(subprocess.run(cmd, env=mpi_env(a.ranks, 1)).returncode)
    comm = None
    if a._worker:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    else:
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    runs = [run_once(a.bed, a.bench_dir, comm, a.wall_face) for _ in range(a.repeats)]
    if comm is None or comm.Get_rank() == 0:
        per = [r["us_per_particle_step"] for r in runs]
        print(json.dumps({
            "benchmark": "dem", "bed": a.bed, "ranks": a.ranks,
            "us_per_particle_step": statistics.median(per), "runs_us_per_particle_step": per,
            "particles": runs[0]["particles"], "timed_steps": runs[0]["steps"],
            "rebuilds_per_run": [r["rebuilds"] for r in runs], "dt_s": runs[0]["dt_s"],
            "skin_m": runs[0]["skin_m"], "wall_triangles": runs[0]["wall_triangles"],
            **({"case": str(PIPE_CASE)} if a.bed == "pipe" else
               {"k_n": 5000.0, "gamma_n": 6000.0, "mu": 0.5, "wall_face_m": a.wall_face}),
            "profile_s_rank0": runs[0]["profile_s"],
            # each rank's share of the first run: its grains, ghosts and pairs, and its
            # phases in µs a step (the step kernel, the ghost exchange and its wait)
            "by_rank": runs[0]["ranks"],
            "wall_pass_us_per_particle_step_rank0": runs[0]["wall_pass_us_per_particle_step"],
            "ms_per_rebuild": runs[0]["ms_per_rebuild"],
        }))


if __name__ == "__main__":
    main()
