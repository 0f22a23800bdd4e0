"""Run a segsim sweep on a Slurm cluster through dask-jobqueue.

This process is the Dask scheduler and the sweep's driver; ``SLURMCluster`` submits the
Dask workers as Slurm jobs, one worker per job, and ``adapt`` keeps between ``--minimum``
and ``--maximum`` of them. Each worker holds the resource ``MPI_SLOTS`` = the cores of its
job, so a case of N ranks runs only where N slots are free, and retires (``--lifetime``)
before the job's walltime: the scheduler then moves the worker's cases elsewhere (they
resume from their checkpoints) and adapt submits a new job. README.md in this directory
says more; docs/deploy.md says what was and was not tried.

    python deploy/slurm/cluster.py SWEEP.toml --out /shared/runs/NAME \\
        --cores 32 --memory 120GB --walltime 04:00:00 [--nodes 1] [--maximum 8] ...

Needs ``pip install dask-jobqueue`` in the environment segsim is installed in (it is not a
dependency of segsim). ``--dry-run`` prints the job script without submitting anything.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The mpiexec wrapper for single-node jobs (Hydra's fork launcher: no srun).
FORK_WRAPPER = HERE / "mpiexec-fork.sh"
#: The lines dask-jobqueue writes for a one-task job, replaced for multi-node jobs.
SINGLE_TASK_DIRECTIVES = ("#SBATCH -n 1", "#SBATCH -N 1", "#SBATCH --cpus-per-task")


def slurm_seconds(walltime: str) -> int:
    """Seconds of a Slurm time limit: ``MM``, ``MM:SS``, ``HH:MM:SS``, ``D-HH``,
    ``D-HH:MM`` or ``D-HH:MM:SS``.

    Raises
    ------
    ValueError
        for anything else.
    """
    m = re.fullmatch(r"(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?", walltime.strip())
    if not m:
        raise ValueError(f"not a Slurm time limit: {walltime!r}")
    days, *rest = m.groups()
    parts = [int(x) for x in rest if x is not None]
    if days is not None:   # D-HH, D-HH:MM, D-HH:MM:SS
        h, mi, s = parts + [0] * (3 - len(parts))
        return int(days) * 86400 + h * 3600 + mi * 60 + s
    if len(parts) == 1:    # MM
        return parts[0] * 60
    if len(parts) == 2:    # MM:SS
        return parts[0] * 60 + parts[1]
    h, mi, s = parts       # HH:MM:SS
    return h * 3600 + mi * 60 + s


def duration_seconds(text: str) -> int:
    """Seconds of ``90s``, ``10m``, ``2h`` or a bare number of seconds."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([smh]?)", text.strip())
    if not m:
        raise ValueError(f"not a duration (like 90s, 10m, 2h): {text!r}")
    return round(float(m.group(1)) * {"": 1, "s": 1, "m": 60, "h": 3600}[m.group(2)])


@dataclass(frozen=True)
class WorkerLayout:
    """What one worker job asks of Slurm and of Dask."""

    slots: int                      #: MPI_SLOTS: ranks the worker may run at once
    threads: int                    #: worker threads: cases it may run at once
    lifetime_s: int                 #: the worker retires after lifetime +- stagger
    stagger_s: int
    worker_extra_args: list[str]
    job_extra_directives: list[str]
    job_directives_skip: list[str]


def worker_layout(cores: int, nodes: int, walltime_s: int, margin_s: int, stagger_s: int,
                  threads: int | None = None, exclusive: bool = False) -> WorkerLayout:
    """The worker of a job of ``nodes`` nodes with ``cores`` cores each.

    - MPI_SLOTS = cores x nodes.
    - Threads: ``cores`` on one node (as many one-rank cases as cores, or fewer larger
      ones); 1 on several nodes, because Hydra fills the first node's slots first, so two
      small cases at once would both land on the first node while the others idle.
    - Lifetime: walltime - margin - stagger, so that even the latest retirement (lifetime +
      stagger) comes ``margin`` before Slurm ends the job. No ``--lifetime-restart``: the
      worker's exit must end the job (adapt then submits a fresh one with a full walltime);
      a restart would bring the worker back in the same job, to be killed at its walltime.

    Raises
    ------
    ValueError
        if the walltime leaves no lifetime of at least 60 s, or a count is < 1.
    """
    if cores < 1 or nodes < 1 or (threads is not None and threads < 1):
        raise ValueError("cores, nodes and threads must be >= 1")
    lifetime = walltime_s - margin_s - stagger_s
    if lifetime < 60:
        raise ValueError(f"walltime {walltime_s} s - margin {margin_s} s - stagger "
                         f"{stagger_s} s leaves the worker {lifetime} s: give a longer "
                         "walltime or a smaller --margin/--stagger")
    slots = cores * nodes
    if threads is None:
        threads = cores if nodes == 1 else 1
    extra = ["--resources", f"MPI_SLOTS={slots}",
             "--lifetime", f"{lifetime}s", "--lifetime-stagger", f"{stagger_s}s"]
    directives: list[str] = []
    skip: list[str] = []
    if nodes > 1:
        # Slurm's picture of the job is what Hydra reads (SLURM_JOB_NODELIST,
        # SLURM_TASKS_PER_NODE): one task slot per core on every node.
        skip = list(SINGLE_TASK_DIRECTIVES)
        directives = [f"--nodes={nodes}", f"--ntasks-per-node={cores}", "--cpus-per-task=1"]
    if exclusive:
        directives.append("--exclusive")
    return WorkerLayout(slots, threads, lifetime, stagger_s, extra, directives, skip)


def clean_slurm_env(environ: dict[str, str]) -> list[str]:
    """Inside a Slurm job (the driver's), remove that job's SLURM_* and SRUN_* variables
    (but SLURM_CONF) from ``environ``, so that the worker jobs it submits, which inherit
    this environment, see only their own. Returns the names removed."""
    if "SLURM_JOB_ID" not in environ:
        return []
    names = [k for k in environ
             if k.startswith(("SLURM_", "SRUN_")) and k != "SLURM_CONF"]
    for k in names:
        del environ[k]
    return names


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Run a segsim sweep on Slurm: this process is the Dask scheduler and "
                    "the sweep's driver; the workers are Slurm jobs (dask-jobqueue).")
    p.add_argument("sweep", type=Path, help="the sweep file (SWEEP.toml)")
    p.add_argument("--out", type=Path, required=True,
                   help="output directory, on a filesystem every node sees at this path")
    p.add_argument("--cores", type=int, required=True, help="cores per node of a worker job")
    p.add_argument("--memory", required=True,
                   help="memory per node of a worker job, e.g. 120GB (sbatch --mem)")
    p.add_argument("--walltime", required=True, help="time limit of a worker job, e.g. 04:00:00")
    p.add_argument("--nodes", type=int, default=1,
                   help="nodes per worker job (default 1; >1 for cases that span nodes)")
    p.add_argument("--threads", type=int, default=None,
                   help="worker threads, i.e. cases at once (default: cores on one node, "
                        "1 on several)")
    p.add_argument("--margin", default="5m",
                   help="retire this long before the walltime (default 5m)")
    p.add_argument("--stagger", default="2m",
                   help="spread the workers' retirements by up to +- this (default 2m)")
    p.add_argument("--minimum", type=int, default=1,
                   help="fewest worker jobs (default 1; at least 1: the sweep checks the "
                        "workers' MPI slots before it submits anything)")
    p.add_argument("--maximum", type=int, default=4, help="most worker jobs (default 4)")
    p.add_argument("--queue", help="partition (sbatch -p)")
    p.add_argument("--account", help="account (sbatch -A)")
    p.add_argument("--exclusive", action="store_true", help="whole nodes (sbatch --exclusive)")
    p.add_argument("--interface", help="network interface of scheduler and workers, e.g. ib0")
    p.add_argument("--local-directory", help="node-local scratch for the workers, e.g. $TMPDIR")
    p.add_argument("--log-dir", type=Path, default=Path("slurm-logs"),
                   help="where the worker jobs' output goes (default ./slurm-logs)")
    p.add_argument("--prologue", action="append", default=[],
                   help="a shell line run before the worker starts (repeatable), "
                        "e.g. 'module load gcc'")
    p.add_argument("--mpiexec",
                   help="the mpiexec the cases use (exported as SEGSIM_MPIEXEC in the jobs); "
                        "default: on one node the wheel's mpiexec with Hydra's fork launcher "
                        f"({FORK_WRAPPER.name}), on several the wheel's mpiexec as it is")
    p.add_argument("--heavy-yield", action="store_true",
                   help="export SEGSIM_MPI_HEAVY_YIELD=1 in the jobs (nodes shared with "
                        "other jobs)")
    p.add_argument("--wait", type=float, default=None,
                   help="seconds to wait for the first worker job to start (default: as "
                        "long as it stays in the queue)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the worker job script and exit; submits nothing")
    args = p.parse_args(argv)
    if not 1 <= args.minimum <= args.maximum:
        p.error("need 1 <= --minimum <= --maximum")
    return args


def prologue(args: argparse.Namespace) -> list[str]:
    """Shell lines of the worker job before the worker starts."""
    lines = list(args.prologue)
    wheel_mpiexec = Path(sys.executable).parent / "mpiexec"
    if args.mpiexec:
        lines.append(f"export SEGSIM_MPIEXEC={args.mpiexec}")
    elif args.nodes == 1:
        lines += [f"export SEGSIM_MPIEXEC_REAL={wheel_mpiexec}",
                  f"export SEGSIM_MPIEXEC={FORK_WRAPPER}"]
    if args.heavy_yield:
        lines.append("export SEGSIM_MPI_HEAVY_YIELD=1")
    return lines


def make_cluster(args: argparse.Namespace, layout: WorkerLayout):
    from dask_jobqueue import SLURMCluster

    args.log_dir.mkdir(parents=True, exist_ok=True)
    return SLURMCluster(
        # nthreads = cores // processes; the job's CPUs come from job_cpu (one node) or
        # from the directives (several nodes)
        cores=layout.threads, processes=1, job_cpu=args.cores, memory=args.memory,
        walltime=args.walltime, queue=args.queue, account=args.account,
        interface=args.interface, local_directory=args.local_directory,
        log_directory=str(args.log_dir), job_name="segsim-worker",
        python=sys.executable,
        worker_extra_args=layout.worker_extra_args,
        job_extra_directives=layout.job_extra_directives,
        job_directives_skip=layout.job_directives_skip,
        job_script_prologue=prologue(args),
    )


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        layout = worker_layout(args.cores, args.nodes, slurm_seconds(args.walltime),
                               duration_seconds(args.margin), duration_seconds(args.stagger),
                               args.threads, args.exclusive)
    except ValueError as exc:
        print(f"cluster.py: {exc}", file=sys.stderr)
        return 2
    try:
        import dask_jobqueue  # noqa: F401
    except ImportError:
        print("cluster.py: dask-jobqueue is not installed here: pip install dask-jobqueue",
              file=sys.stderr)
        return 2
    removed = clean_slurm_env(os.environ)
    if removed:
        print(f"cluster.py: not passing this job's {len(removed)} SLURM_*/SRUN_* variables "
              "on to the worker jobs", file=sys.stderr)
    print(f"cluster.py: worker jobs of {args.nodes} node(s) x {args.cores} cores: "
          f"MPI_SLOTS={layout.slots}, {layout.threads} thread(s), retiring after "
          f"{layout.lifetime_s} s +- {layout.stagger_s} s of {args.walltime}", file=sys.stderr)

    # scancel and the end of the driver's own time limit send SIGTERM: handled like a
    # Ctrl-C, so that the sweep stops its running cases (resumable) and the worker jobs
    # are cancelled on the way out.
    signal.signal(signal.SIGTERM, _interrupt)
    cluster = make_cluster(args, layout)
    try:
        if args.dry_run:
            print(cluster.job_script())
            return 0
        try:
            from solver.sweep import run_sweep
        except ImportError as exc:
            print(f"cluster.py: cannot import solver.sweep.run_sweep ({exc}): install "
                  "segsim (with its sweep layer) into this environment", file=sys.stderr)
            return 2
        from distributed import Client

        cluster.adapt(minimum_jobs=args.minimum, maximum_jobs=args.maximum)
        print(f"cluster.py: scheduler at {cluster.scheduler_address}, "
              f"dashboard {cluster.dashboard_link}", file=sys.stderr)
        with Client(cluster) as client:
            print("cluster.py: waiting for the first worker job to start", file=sys.stderr)
            client.wait_for_workers(1, timeout=args.wait)
            result = run_sweep(args.sweep, args.out, client=client)
        counts = getattr(result, "counts", None)
        print(f"cluster.py: sweep ended{f' {counts}' if counts else ''}; results in "
              f"{args.out}", file=sys.stderr)
        return 0 if getattr(result, "ok", True) else 1
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
