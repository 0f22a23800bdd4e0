"""Sweep the reference case over the oscillation period and the particle density.

    python docs/examples/sweep_period_density.py [--scheduler tcp://HOST:8786] [--out DIR]
                                                 [--base CASE] [--periods N]

Plain Python on the public API: a ``dask.distributed.Client`` (a local cluster sized to
this machine unless ``--scheduler`` names one), a sweep built as data, ``run_sweep``, and
the consolidated store read back with xarray. The 2 periods x 2 densities make 4 cases
from 2 settled beds (the bed depends on the density, not on the period).
``--base``/``--periods`` give a smaller case (the tests run it so).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from distributed import Client

from solver.sweep import local_cluster, open_sweep, parse_sweep, run_sweep


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scheduler", default=None)
    p.add_argument("--out", default="runs/period-density")
    p.add_argument("--base", default="oscillating_pipe", help="base case (name or path)")
    p.add_argument("--periods", type=float, default=None, help="run.periods of every case")
    args = p.parse_args()

    sweep = parse_sweep({
        "sweep": {"name": "period-density", "base": args.base, "ranks": 1},
        "set": {} if args.periods is None else {"run.periods": args.periods},
        "axis": [{"field": "drive.period", "values": [0.18, 0.36]},
                 {"field": "species[*].density", "values": [1996.4, 2650.0]}],
    }, source="sweep_period_density.py", base_dir=Path.cwd())

    cluster = None if args.scheduler else local_cluster()
    with Client(args.scheduler or cluster) as client:
        result = run_sweep(sweep, args.out, client)
    if cluster is not None:
        cluster.close()

    ds = open_sweep(args.out)
    print(f"{result.counts} in {result.wall_s:.1f} s ({result.bed_tasks} bed tasks)")
    print("final segregation index (rows: period in s, columns: density in kg/m3)")
    index = ds["segregation_index"].load()
    print("        " + "".join(f"{d:>10g}" for d in ds["density"].values))
    for i, period in enumerate(ds["period"].values):
        print(f"{period:>8g}" + "".join(f"{v:>10.4f}" for v in index.values[i]))


if __name__ == "__main__":
    main()
