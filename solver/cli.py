"""The ``segsim`` command line: ``segsim validate``, ``segsim run`` and ``segsim plot``.

Exit codes of ``segsim validate`` (docs/cli.md): 0 every measurement passed; 1 at least one
failed (all are still run and printed); 2 a usage error: an unknown case name, a malformed
``--set`` (no ``=``, a parameter no named case has, a value of the wrong type, or one the
case rejects), or a bad option. ``segsim run``: see :func:`solver.cases.run.run_case_file`.
``segsim plot OUT``: 0 the figures were written (their paths printed); 2 OUT has no metrics
store (the message names the path).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from solver.cases.overrides import UsageError, shipped_cases
from solver.cases.overrides import parse_sets as _parse_sets


def _validate_overrides(overrides: dict[str, Any], names: list[str], cases: dict[str, Any]
                        ) -> dict[str, dict[str, Any]]:
    """Per case, the overrides that are its parameters, type-checked; raises
    :class:`UsageError` naming any key no named case has, or any value of the wrong type."""
    from solver.validation.registry import check_parameter

    unused = sorted(set(overrides) - {k for n in names for k in cases[n].defaults})
    if unused:
        known = ", ".join(f"{n}: {', '.join(sorted(cases[n].defaults))}" for n in names)
        raise UsageError(f"--set {', '.join(unused)}: not a parameter of "
                         f"{', '.join(names)} (parameters: {known})")
    per_case = {}
    for name in names:
        mine = {}
        for k, v in overrides.items():
            if k in cases[name].defaults:
                try:
                    mine[k] = check_parameter(name, k, v, cases[name].defaults[k])
                except ValueError as exc:
                    raise UsageError(f"--set {exc}") from None
        per_case[name] = mine
    return per_case


def cmd_validate(args: argparse.Namespace) -> int:
    from solver import studies
    from solver.validation import all_cases, run_case

    studies.load()   # the validation cases that run whole cases (the bed's), beside the rest
    cases = all_cases()
    if args.list:
        for name in sorted(cases):
            print(f"{name:<22} {cases[name].description}")
        return 0
    names = args.names or sorted(cases)
    unknown = [n for n in names if n not in cases]
    try:
        if unknown:
            raise UsageError(f"unknown validation case(s) {', '.join(unknown)}; known: "
                             f"{', '.join(sorted(cases))}")
        per_case = _validate_overrides(_parse_sets(args.set), names, cases)
    except UsageError as exc:
        print(f"segsim: {exc}", file=sys.stderr)
        return 2
    failed = 0
    for name in names:
        mine = per_case[name]
        try:
            measurements = run_case(name, reduced=args.reduced, **mine)
        except (ValueError, TypeError, ArithmeticError) as exc:
            if not mine:
                raise   # a bug, not bad input: the traceback says where
            sets = " ".join(f"--set {k}={v!r}" for k, v in mine.items())
            print(f"segsim: {name}: {sets} rejected: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            return 2
        for m in measurements:
            failed += not m.passed
            if args.json:
                print(json.dumps(m.as_json(), default=float), flush=True)
            else:
                status = "PASS" if m.passed else "FAIL"
                # the scalar parameters; series and tables are in --json
                sub = ", ".join(f"{k}={v}" for k, v in m.params.items() if _scalar(v))
                if m.passed_override is not None:   # a range or yes/no check
                    check = "(a range check: its bounds in the case's docstring)"
                else:
                    tol = f"±{m.tolerance:g}" + ("" if m.absolute else " rel")
                    check = (f"expected {m.expected:<12.6g} rel.err {m.rel_error:.2e} "
                             f"(tol {tol})")
                print(f"{status}  {m.name:<14} measured {m.measured:<12.6g} {check}  {sub}",
                      flush=True)
    return 1 if failed else 0


def draw_figures(out: Any) -> None:
    """The figures of a finished run with a metrics store (``segsim plot``), said on stderr,
    unless its case says ``[output] figures = false``; a run's results stand without them,
    so a failure only says how to draw them again."""
    import time

    from solver.cases.schema import CaseError, read_case_data
    from solver.io.rundir import RunDirectory

    run_dir = RunDirectory(out)
    if not run_dir.metrics.is_dir():
        return
    try:   # the case as run (validated before it ran)
        wanted = read_case_data(run_dir.case_copy).get("output", {}).get("figures", True)
    except (OSError, CaseError):   # no readable copy (an older run's directory): draw them
        wanted = True
    if not wanted:
        return
    from solver.plot import plot_run

    t0 = time.perf_counter()
    try:
        figures = plot_run(run_dir.path)
    except Exception as exc:   # noqa: BLE001 -- any failure of the plotting is reported
        print(f"segsim: the figures failed ({type(exc).__name__}: {exc}): run segsim plot "
              f"{run_dir.path}", file=sys.stderr)
        return
    print(f"segsim: {len(figures)} figures in {run_dir.figures} "
          f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)


def cmd_run(args: argparse.Namespace) -> int:
    from solver.cases.run import run_case_file

    try:
        overrides = _parse_sets(args.set)
    except UsageError as exc:
        print(f"segsim run: {exc}", file=sys.stderr)
        return 2
    return run_case_file(args.case, ranks=args.ranks, out=args.out, resume=args.resume,
                         overrides=overrides, finished=draw_figures)


def cmd_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from solver.plot import plot_run, plot_sweep

    try:
        from solver.sweep.store import STORE

        sweep = (Path(args.out) / STORE).is_dir()
        paths = plot_sweep(args.out) if sweep else plot_run(args.out)
    except FileNotFoundError as exc:
        print(f"segsim: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from solver.cases.schema import CaseError
    from solver.sweep import load_sweep, run_sweep

    try:
        sweep = load_sweep(args.sweep)
    except CaseError as exc:
        print(exc, file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / sweep.name
    client = None
    if args.scheduler:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout=args.connect_timeout)
        except OSError as exc:
            print(f"segsim sweep: --scheduler {args.scheduler}: cannot connect: {exc}",
                  file=sys.stderr)
            return 3
    print(f"segsim sweep: {sweep.name}: {len(sweep.cases)} cases on "
          f"{args.scheduler or 'a local cluster'} -> {out.absolute()}", file=sys.stderr)
    try:
        result = run_sweep(sweep, out, client, worker_wait=args.worker_wait)
    except CaseError as exc:
        print(exc, file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
    counts = ", ".join(f"{n} {s}" for s, n in result.counts.items())
    print(f"segsim sweep: {counts} ({result.skipped} already finished, {result.bed_tasks} "
          f"bed task(s)) in {result.wall_s:.1f} s; store {out.absolute() / 'sweep.zarr'}",
          file=sys.stderr)
    if result.interrupted:
        print("segsim sweep: interrupted; run the same command again to continue",
              file=sys.stderr)
        return 130
    return 0 if result.ok else 1


#: ``segsim --help``'s description (the module docstring is for readers of the code).
HELP = """segsim: CFD-DEM simulation of size segregation in a particle bed under oscillating
liquid flow. `segsim run oscillating_pipe` runs the reference case; `segsim COMMAND
--help` tells more of each command; docs/cli.md has the exit codes and every file a
run writes."""


def _scalar(value: Any) -> bool:
    return isinstance(value, str | bool | int | float) or value is None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="segsim", description=HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    v = sub.add_parser("validate", help="run validation cases against analytic answers")
    v.add_argument("names", nargs="*", help="case names (all by default)")
    v.add_argument("--json", action="store_true", help="one JSON object per line")
    v.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case parameter (repeatable)")
    v.add_argument("--reduced", action="store_true",
                   help="the reduced sizes the default test suite uses")
    v.add_argument("--list", action="store_true",
                   help="list the validation cases (name and what each checks) and exit")
    v.set_defaults(func=cmd_validate)

    r = sub.add_parser("run", help="run a case file")
    r.add_argument("case", help="a case file (CASE.toml), or the name of a case shipped with "
                                "segsim: " + ", ".join(shipped_cases()))
    r.add_argument("--ranks", type=int, default=None,
                   help="MPI ranks (default: run.ranks of the case, else 2 capped at the core "
                        "count, as in sweeps and the service)")
    r.add_argument("--out", default=None, help="output directory (default: from case)")
    r.add_argument("--resume", action="store_true",
                   help="continue the unfinished run in the output directory from its "
                        "last checkpoint, or extend a finished one to a later end (with "
                        "--set run.periods=...)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a case field by its dotted name, e.g. drive.u0=0.2 or "
                        "species[1].count=400 (repeatable; validated like the file)")
    r.set_defaults(func=cmd_run)

    sw = sub.add_parser("sweep", help="run a parameter sweep (a Dask task graph)")
    sw.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file (docs/sweeps.md)")
    sw.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                    help="a running Dask scheduler (default: a local cluster sized to this "
                         "machine)")
    sw.add_argument("--out", default=None, help="output directory (default: "
                    "runs/<sweep name>); a previous run of the same sweep there continues")
    sw.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                    help="seconds to wait for the scheduler")
    sw.add_argument("--worker-wait", type=float, default=30.0, metavar="S",
                    help="seconds to wait for a first worker to join the scheduler")
    sw.set_defaults(func=cmd_sweep)

    # Further commands from other packages (``segsim serve`` from the service), by entry
    # point: the solver does not import them.
    from importlib.metadata import entry_points

    for ep in entry_points(group="segsim.commands"):
        ep.load()(sub)

    pl = sub.add_parser("plot", help="figures of a run's segregation metrics (PNG)")
    pl.add_argument("out", metavar="OUT", help="the run's output directory (with "
                    "metrics.zarr), or a sweep's (with sweep.zarr); the figures go into "
                    "OUT/figures/")
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``segsim`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
