"""The DEM throughput benchmark (../shared/bench/BENCH_DEM.md) run by LIGGGHTS, beside dem.py.

    python benchmarks/dem_liggghts.py --bed small --ranks 1 --repeats 3

writes the bed as a LIGGGHTS data file and ``liggghts/in.bench`` (filled in) into a
temporary directory, runs ``liggghts`` there under OpenMPI's ``mpirun`` --repeats times
and prints one JSON object shaped like dem.py's: ``us_per_particle_step`` is the median
of the timed ``run``'s "Loop time" / (steps x particles), in µs (``--keep DIR`` keeps the
case and the last log there). Needs the Debian/Ubuntu package (``apt-get install
liggghts``, 3.8.0), which links OpenMPI (libmpi.so.40), so the ``mpirun`` is
``/usr/bin/mpirun.openmpi`` (``--mpirun`` to change it).

The case, as BENCH_DEM.md: x periodic over [0, lx], flat walls at y = 0 and y = ly, a
floor at z = 0, open top (a fixed 'f' bound at 10x the bed top; any particle lost there
stops the run, ``thermo_modify lost error``); k_n = 5000 N/m, k_t = 2/7 k_n, mu = 0.5,
eta_n = gamma_n m* with gamma_n = 6000 1/s, eta_t = eta_n / 2; gravity 9.81 m/s² along
-z; dt = 1e-5 s; skin 0.5 mm, rebuilt on the displacement criterion (``delay 0``);
2,000 + 20,000 steps (small) or 200 + 500 (large). Types 1, 2 are the 2 mm and 3 mm
spheres, type 3 the walls (every type pair has the same values). ``processors * 1 1``
splits along x only (what LIGGGHTS' default grid picks for these boxes anyway).

Verified against the LIGGGHTS-PUBLIC 3.8.0 source (src/version_liggghts.txt "3.8.0") and
this binary:
- ``pair_style gran model hooke/stiffness tangential history`` and the same models in
  ``fix wall/gran ... primitive type 3 yplane|zplane pos``: F_n = kn δ - gamman m* v_n;
  kn, kt, gamman, gammat, coefficientFriction are ``fix property/global ...
  peratomtypepair`` tables (src/global_properties.cpp); ``absolute_damping off`` (the
  default, set explicitly) multiplies gamman and gammat by m* (normal_model_hooke_stiffness.h);
  ``tangential_damping`` defaults on; ``limitForce`` off (an attractive dashpot force is
  kept, as in our model). For a wall m* is the particle's mass (fix_wall_gran_base.h).
  HOOKE_STIFFNESS is off by default in LIGGGHTS' CMake build, but Debian's has it.
- ``communicate single vel yes``: 3.8 has no ``comm_modify`` (a later LAMMPS command).
- tangential history (tangential_model_history.h): ξ += v_t dt, projected onto the
  tangent plane (not rescaled); F_t = -kt ξ - gammat m* v_t while kt|ξ| <= mu |F_n|, else
  F_t = -kt ξ scaled to mu |F_n| with no dashpot and ξ reset to match. Ours
  (solver/dem/kernels.py) caps the whole F_t (spring + dashpot) at mu max(F_n, 0), keeps
  |ξ| on rotation and weights the dashpots of a contact that opens or closes within a
  step: about the same work per contact, slightly different sliding physics.

The JSON also gives the end state from thermo (max speed, min/mean/max z: a wrong model
shows as a bed that moves or falls through the floor), the neighbour-list builds of the
timed run, and checks that LIGGGHTS' atom count equals the CSV's.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import re
import shutil
import statistics
import string
import subprocess
import sys
import tempfile
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "bench"
TEMPLATE = Path(__file__).resolve().parent / "liggghts" / "in.bench"
BEDS = {  # box (m) and step counts from BENCH_DEM.md
    "small": {"lx": 0.090, "ly": 0.050, "warmup": 2000, "timed": 20000},
    "large": {"lx": 0.417743, "ly": 0.232079, "warmup": 200, "timed": 500},
}
K_N, K_T, GAMMA_N, GAMMA_T, MU = 5000.0, 5000.0 * 2.0 / 7.0, 6000.0, 3000.0, 0.5
DT, SKIN, GRAVITY, THERMO_EVERY, TOP_FACTOR = 1e-5, 0.0005, 9.81, 10000, 10.0
MPIRUN = "/usr/bin/mpirun.openmpi"
# the columns of in.bench's thermo_style, in order
THERMO = ("step", "atoms", "kinetic_energy_J", "max_speed_m_s", "min_z_m", "mean_z_m", "max_z_m")
LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


class _Template(string.Template):
    delimiter = "@"   # LIGGGHTS uses $ for its own variables


def load_bed(path: Path) -> list[tuple[int, float, float, float, float, float]]:
    """(id, diameter, density, x, y, z) rows of a bench CSV."""
    with gzip.open(path, "rt") as f:
        rows = [ln.strip().split(",") for ln in f if ln.strip() and not ln.startswith("#")]
    col = {h: k for k, h in enumerate(rows[0])}
    keys = ("diameter_m", "density_kg_m3", "x_m", "y_m", "z_m")
    return [(int(r[col["id"]]), *(float(r[col[k]]) for k in keys)) for r in rows[1:]]


def write_case(bed: str, rows: list, where: Path) -> dict:
    """Write bed.data and in.bench into ``where``; return the bed top and the box height."""
    cfg = BEDS[bed]
    diameters = sorted({r[1] for r in rows})
    n_types = len(diameters) + 1                       # + the walls' type
    top = max(r[5] + 0.5 * r[1] for r in rows)
    lines = ["LIGGGHTS data file: BENCH_DEM.md " + bed + " bed", "",
             f"{len(rows)} atoms", f"{n_types} atom types", "",
             f"0.0 {cfg['lx']!r} xlo xhi", f"0.0 {cfg['ly']!r} ylo yhi",
             f"0.0 {TOP_FACTOR * top!r} zlo zhi", "", "Atoms", ""]
    lines += [f"{i} {diameters.index(d) + 1} {d!r} {rho!r} {x!r} {y!r} {z!r}"
              for i, d, rho, x, y, z in rows]
    (where / "bed.data").write_text("\n".join(lines) + "\n")
    tables = {name: " ".join([repr(v)] * n_types**2)      # every type pair the same
              for name, v in (("kn", K_N), ("kt", K_T), ("gamman", GAMMA_N),
                              ("gammat", GAMMA_T), ("mu", MU))}
    fields = {"n_species": len(diameters), "n_types": n_types, "wall_type": n_types,
              "skin": SKIN, "dt": DT, "ly": cfg["ly"], "g": GRAVITY,
              "thermo": THERMO_EVERY, "warmup": cfg["warmup"], "timed": cfg["timed"], **tables}
    (where / "in.bench").write_text(_Template(TEMPLATE.read_text()).substitute(fields))
    return {"bed_top_m": top, "z_top_m": TOP_FACTOR * top}


def parse_log(text: str) -> dict:
    """The timed (last) run of a LIGGGHTS log: loop time, counts, end thermo, neighbour builds."""
    loops = list(LOOP.finditer(text))
    if len(loops) != 2:
        raise RuntimeError(f"expected 2 runs in the log, found {len(loops)}:\n{text[-2000:]}")
    last = loops[-1]
    wall, procs, steps, atoms = float(last[1]), int(last[2]), int(last[3]), int(last[4])
    run_text = text[loops[0].end():last.start()]        # the timed run's thermo block
    header = re.search(r"^\s*Step\s+Atoms\s.*$", run_text, re.M)
    thermo_rows = [ln.split() for ln in run_text[header.end():].splitlines()
                   if ln.split() and ln.split()[0].isdigit()]
    start, end = (dict(zip(THERMO, map(float, r), strict=True))
                  for r in (thermo_rows[0], thermo_rows[-1]))
    after = text[last.end():]
    builds = re.search(r"Neighbor list builds = (\d+)", after)
    dangerous = re.search(r"Dangerous builds = (\d+)", after)
    breakdown = {m[1].lower(): float(m[2]) for m in
                 re.finditer(r"^(\w+)\s+time \(%\) = ([\d.eE+-]+)", after, re.M)}
    return {"wall_s": wall, "procs": procs, "steps": steps, "atoms": atoms,
            "start_thermo": start, "end_thermo": end,
            "neighbor_builds": int(builds[1]) if builds else None,
            "dangerous_builds": int(dangerous[1]) if dangerous else None,
            "breakdown_s": breakdown}


def run_once(cmd: list[str], where: Path, env: dict) -> tuple[dict, str]:
    log = where / "log.liggghts"
    log.unlink(missing_ok=True)
    proc = subprocess.run(cmd, cwd=where, env=env, capture_output=True, text=True)
    text = log.read_text() if log.exists() else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n"
                           f"{proc.stdout[-3000:]}{proc.stderr[-3000:]}{text[-3000:]}")
    return parse_log(text), text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bed", choices=list(BEDS), default="small")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--bench-dir", type=Path, default=BENCH_DIR)
    ap.add_argument("--mpirun", default=MPIRUN if os.access(MPIRUN, os.X_OK) else "mpirun")
    ap.add_argument("--keep", type=Path, default=None,
                    help="write the case and logs here instead of a temporary directory")
    a = ap.parse_args()
    liggghts = shutil.which("liggghts")
    if liggghts is None:
        sys.exit("liggghts is not on PATH: install it with `apt-get install liggghts` "
                 "(Debian/Ubuntu, LIGGGHTS-PUBLIC 3.8.0)")
    mpirun = shutil.which(a.mpirun)
    if mpirun is None:
        sys.exit(f"no {a.mpirun}: install OpenMPI's (`apt-get install openmpi-bin`)")

    rows = load_bed(a.bench_dir / f"{a.bed}_bed.csv.gz")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMI", "PMIX"))}
    env.update(OMP_NUM_THREADS="1", OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(a.ranks),
           liggghts, "-in", "in.bench", "-log", "log.liggghts", "-screen", "none"]
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="dem_liggghts_") as tmp:
        where = a.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        case = write_case(a.bed, rows, where)
        results = [run_once(cmd, where, env) for _ in range(a.repeats)]
    runs = [r for r, _ in results]
    version = re.search(r"LIGGGHTS \(Version ([^,)]+)", results[0][1])
    for r in runs:
        if r["atoms"] != len(rows) or r["procs"] != a.ranks:
            sys.exit(f"LIGGGHTS ran {r['atoms']} atoms on {r['procs']} procs, "
                     f"expected {len(rows)} on {a.ranks}")
    per = [r["wall_s"] / (r["steps"] * r["atoms"]) * 1e6 for r in runs]
    print(json.dumps({
        "benchmark": "dem-liggghts", "bed": a.bed, "ranks": a.ranks,
        "us_per_particle_step": statistics.median(per), "runs_us_per_particle_step": per,
        "particles": runs[0]["atoms"], "timed_steps": runs[0]["steps"],
        "liggghts_version": version[1] if version else None,
        "neighbor_builds_per_run": [r["neighbor_builds"] for r in runs],
        "dangerous_builds_per_run": [r["dangerous_builds"] for r in runs],
        "dt_s": DT, "skin_m": SKIN, "k_n": K_N, "k_t": K_T, "gamma_n": GAMMA_N,
        "gamma_t": GAMMA_T, "mu": MU, "gravity": GRAVITY,
        "contact_model": "hooke/stiffness tangential history absolute_damping off",
        "box_m": [BEDS[a.bed]["lx"], BEDS[a.bed]["ly"], case["z_top_m"]],
        "bed_top_m": case["bed_top_m"],
        "timed_start_state": runs[-1]["start_thermo"], "end_state": runs[-1]["end_thermo"],
        "breakdown_s_last_run": runs[-1]["breakdown_s"],
        "mpirun": mpirun, "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }))


if __name__ == "__main__":
    main()
