"""The ``segsim`` command line: ``segsim validate`` and ``segsim run``."""

from __future__ import annotations

import argparse
import ast
import json
import sys
from typing import Any


def _parse_value(text: str) -> Any:
    """``--set`` values: Python literals (1, 2.5, True, [1, 2]) or else plain strings."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _parse_sets(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"segsim: --set expects key=value, got {item!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def cmd_validate(args: argparse.Namespace) -> int:
    from solver.validation import all_cases, run_case

    cases = all_cases()
    names = args.names or sorted(cases)
    unknown = [n for n in names if n not in cases]
    if unknown:
        print(f"segsim: unknown validation case(s) {unknown}; known: {sorted(cases)}",
              file=sys.stderr)
        return 2
    overrides = _parse_sets(args.set)
    unused = set(overrides) - {k for n in names for k in cases[n].defaults}
    if unused:
        print(f"segsim: --set {sorted(unused)} is not a parameter of {names}", file=sys.stderr)
        return 2
    failed = 0
    for name in names:
        mine = {k: v for k, v in overrides.items() if k in cases[name].defaults}
        for m in run_case(name, reduced=args.reduced, **mine):
            failed += not m.passed
            if args.json:
                print(json.dumps(m.as_json(), default=float), flush=True)
            else:
                status = "PASS" if m.passed else "FAIL"
                tol = f"±{m.tolerance:g}" + ("" if m.absolute else " rel")
                sub = ", ".join(f"{k}={v}" for k, v in m.params.items())
                print(f"{status}  {m.name:<14} measured {m.measured:<12.6g} expected "
                      f"{m.expected:<12.6g} rel.err {m.rel_error:.2e} (tol {tol})  {sub}",
                      flush=True)
    return 1 if failed else 0


def cmd_run(args: argparse.Namespace) -> int:
    from solver.cases.run import run_case_file

    return run_case_file(args.case, ranks=args.ranks, out=args.out, resume=args.resume)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="segsim", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    v = sub.add_parser("validate", help="run validation cases against analytic answers")
    v.add_argument("names", nargs="*", help="case names (all by default)")
    v.add_argument("--json", action="store_true", help="one JSON object per line")
    v.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case parameter (repeatable)")
    v.add_argument("--reduced", action="store_true",
                   help="the reduced sizes the default test suite uses")
    v.set_defaults(func=cmd_validate)

    r = sub.add_parser("run", help="run a case file")
    r.add_argument("case", help="path to CASE.toml")
    r.add_argument("--ranks", type=int, default=None, help="MPI ranks (default: from case)")
    r.add_argument("--out", default=None, help="output directory (default: from case)")
    r.add_argument("--resume", action="store_true",
                   help="continue the unfinished run in the output directory from its "
                        "last checkpoint")
    r.set_defaults(func=cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
