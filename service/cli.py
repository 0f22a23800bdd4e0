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
