"""``segsim serve``: the HTTP service in uvicorn. Registered as a ``segsim`` subcommand
through the ``segsim.commands`` entry point, so the solver never imports the service."""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    """Add ``serve`` to the ``segsim`` subcommands."""
    p = sub.add_parser("serve", help="the HTTP service (FastAPI + uvicorn)")
    p.add_argument("--host", default=None, help="address to bind (default 127.0.0.1; "
                   "another needs SEGSIM_API_TOKEN)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: a "
                   "local cluster sized to this machine)")
    p.add_argument("--data", default=None, help="data directory (default ./segsim-data)")
    p.set_defaults(func=serve)


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app
    from service.settings import Settings

    given = {k: v for k, v in (("host", args.host), ("port", args.port),
                               ("scheduler", args.scheduler), ("data", args.data))
             if v is not None}
    settings = Settings(**given)
    try:
        app = create_app(settings)
    except ValueError as exc:
        print(f"segsim serve: {exc}", file=sys.stderr)
        return 2
    print(f"segsim serve: http://{settings.host}:{settings.port}/ (data in "
          f"{settings.data.absolute()}, scheduler {settings.scheduler or 'local'})",
          file=sys.stderr, flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning")
    return 0


# -- the client's verbs: segsim submit, status, fetch ------------------------------------
#: Exit codes of the client's verbs (docs/service.md).
EXIT_OK, EXIT_NOT_FINISHED, EXIT_REFUSED, EXIT_UNREACHABLE = 0, 1, 2, 3


def _server_options(p) -> None:
    p.add_argument("--server", default=None, metavar="URL", help="the service (default "
                   "$SEGSIM_SERVER, else http://127.0.0.1:8000)")
    p.add_argument("--token", default=None, help="its bearer token (default "
                   "$SEGSIM_API_TOKEN)")


def register_submit(sub) -> None:
    """Add ``submit`` to the ``segsim`` subcommands."""
    p = sub.add_parser("submit", help="submit a case or sweep file to a segsim service")
    p.add_argument("case", metavar="CASE.toml", help="a case file, a sweep file (with a "
                   "[sweep] table), or the name of a case shipped with segsim")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a case field by its dotted name, as segsim run --set")
    p.add_argument("--wait", action="store_true", help="wait until it has ended, with a "
                   "progress bar; exit 0 only if it finished")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="with --wait: give up after this long (exit 1)")
    _server_options(p)
    p.set_defaults(func=submit)


def register_status(sub) -> None:
    """Add ``status`` to the ``segsim`` subcommands."""
    p = sub.add_parser("status", help="the state of a case or sweep on a segsim service")
    p.add_argument("id", metavar="ID", help="a case's or sweep's id")
    p.add_argument("--json", action="store_true", help="print the service's JSON")
    _server_options(p)
    p.set_defaults(func=status)


def register_fetch(sub) -> None:
    """Add ``fetch`` to the ``segsim`` subcommands."""
    p = sub.add_parser("fetch", help="download a case's metrics.zarr and figures from a "
                       "segsim service")
    p.add_argument("id", metavar="ID", help="a case's id (a sweep's: each of its cases)")
    p.add_argument("--out", required=True, metavar="DIR", help="where: DIR/metrics.zarr, "
                   "DIR/figures/, DIR/case.json (a sweep: DIR/<case id>/... and "
                   "DIR/sweep.json)")
    _server_options(p)
    p.set_defaults(func=fetch)


def _client(args: argparse.Namespace):
    from service.client import Client

    return Client(args.server, args.token)


def _calling(verb: str, call) -> int:
    """``call()``'s exit code; a refusal (4xx) is exit 2 with the service's messages, one
    a line, and a service that cannot be reached (or answers 5xx) exit 3."""
    import httpx

    from service.client import ServiceError

    try:
        return call()
    except ServiceError as exc:
        for line in exc.messages():
            print(f"segsim {verb}: {line}", file=sys.stderr)
        return EXIT_REFUSED if exc.status < 500 else EXIT_UNREACHABLE
    except httpx.HTTPError as exc:
        print(f"segsim {verb}: cannot reach the service: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE


def _describe(view: dict) -> str:
    """One line of a case's or sweep's state."""
    from service.client import _progress

    _, note = _progress(view)
    reason = f" ({view['reason']})" if view.get("reason") else ""
    return f"{view['kind']} {view['id']} {view.get('name') or ''}: {view['state']}" + (
        f", {note}" if note != view["state"] else "") + reason


def submit(args: argparse.Namespace) -> int:
    from pathlib import Path

    from service.client import read_toml, sweep_body
    from solver.cases.overrides import UsageError, parse_sets

    try:
        sets = parse_sets(args.set)
    except UsageError as exc:
        print(f"segsim submit: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    path = Path(args.case)
    if not path.is_file() and (len(path.parts) != 1 or path.suffix not in ("", ".toml")):
        print(f"segsim submit: {path}: no such file", file=sys.stderr)
        return EXIT_REFUSED

    def call() -> int:
        with _client(args) as api:
            if path.is_file():
                data = read_toml(path)
                if "sweep" in data:
                    view = api.submit_sweep(sweep_body(data, path.parent))
                else:
                    view = api.submit_case(data, set=sets)
            else:   # a shipped case's name: the service has it
                view = api.submit_case(base=path.stem, set=sets)
            print(view["id"], flush=True)
            print(f"segsim submit: {_describe(view)}", file=sys.stderr, flush=True)
            if not args.wait:
                return EXIT_OK
            wait = api.wait_sweep if view["kind"] == "sweep" else api.wait
            try:
                view = wait(view["id"], timeout=args.timeout)
            except TimeoutError as exc:
                print(f"segsim submit: {exc}", file=sys.stderr)
                return EXIT_NOT_FINISHED
            print(f"segsim submit: {_describe(view)}", file=sys.stderr)
            return EXIT_OK if view["state"] == "finished" else EXIT_NOT_FINISHED

    return _calling("submit", call)


def _job(api, job_id: str) -> dict:
    """The case or sweep ``job_id`` (its kind is not in the id)."""
    from service.client import ServiceError

    try:
        return api.case(job_id)
    except ServiceError as exc:
        if exc.status != 404:
            raise
        return api.sweep(job_id)


def status(args: argparse.Namespace) -> int:
    import json

    def call() -> int:
        with _client(args) as api:
            view = _job(api, args.id)
        if args.json:
            print(json.dumps(view, indent=1))
            return EXIT_OK
        print(_describe(view))
        for c in view.get("cases", []):
            values = ", ".join(f"{k}={v}" for k, v in c["values"].items())
            si = c["segregation_index"]
            print(f"  {c['case_id']} {values}: {c['state']}"
                  + (f", segregation index {si:.4f}" if si is not None else ""))
        return EXIT_OK

    return _calling("status", call)


def _fetch_case(api, view: dict, out) -> None:
    import json

    out.mkdir(parents=True, exist_ok=True)
    (out / "case.json").write_text(json.dumps(view, indent=1), encoding="utf-8")
    if view["links"].get("metrics.zarr.zip"):
        store = api.download_metrics(view["id"], out)
        print(f"segsim fetch: {store}", file=sys.stderr)
    for name in view["figures"]:
        (out / "figures").mkdir(exist_ok=True)
        (out / "figures" / f"{name}.png").write_bytes(api.figure(view["id"], name))
    if view["figures"]:
        print(f"segsim fetch: {len(view['figures'])} figures in {out / 'figures'}",
              file=sys.stderr)


def fetch(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    def call() -> int:
        out = Path(args.out)
        with _client(args) as api:
            view = _job(api, args.id)
            if view["kind"] == "case":
                if not view["links"].get("metrics.zarr.zip"):
                    print(f"segsim fetch: {_describe(view)}: no metrics yet",
                          file=sys.stderr)
                    return EXIT_NOT_FINISHED
                _fetch_case(api, view, out)
                return EXIT_OK
            out.mkdir(parents=True, exist_ok=True)
            (out / "sweep.json").write_text(json.dumps(view, indent=1), encoding="utf-8")
            for c in view["cases"]:
                _fetch_case(api, api.case(c["case_id"]), out / c["case_id"])
            return EXIT_OK

    return _calling("fetch", call)
