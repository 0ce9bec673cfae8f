"""The browser app: ``gaitpredict serve``."""

from __future__ import annotations

import sys
from pathlib import Path

from gaitpredict.cli.common import count
from gaitpredict.errors import GaitError


def cmd_serve(args) -> int:
    try:
        import uvicorn

        from gaitpredict.serve.app import create_app
    except ImportError as exc:
        raise GaitError(f"gaitpredict serve needs the serve extra ({exc.name} is missing): "
                        "pip install -c requirements.lock -e '.[serve]'") from None
    if not 1 <= args.port <= 65535:
        raise GaitError(f"--port {args.port}: expected 1..65535")
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"gaitpredict serve: WARNING: listening on {args.host}: anyone who can reach this machine on port "
              f"{args.port} can start predictions and read every run in {args.runs}; there is no login",
              file=sys.stderr)
    from gaitpredict.rundir import check_writable

    check_writable(Path(args.runs))
    app = create_app(Path(args.runs), max_waiting=args.queue)
    print(f"gaitpredict serve: http://{'[' + args.host + ']' if ':' in args.host else args.host}:{args.port}/  "
          f"(runs in {Path(args.runs).resolve()}; Ctrl-C stops, an unfinished run resumes on the next start)")
    try:
        # open event streams must not hold a Ctrl-C: a few seconds' grace, then they are closed
        uvicorn.run(app, host=args.host, port=args.port, log_level="warning", timeout_graceful_shutdown=3)
    except OSError as exc:
        raise GaitError(f"cannot listen on {args.host}:{args.port} ({exc.strerror or exc})") from None
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("serve", help="the browser app: change a scenario, watch the new gait (docs/serve.md)")
    p.add_argument("--port", type=count(1), default=8765)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, this machine only; "
                   "0.0.0.0 opens it to the network, with a warning)")
    p.add_argument("--runs", default="runs", metavar="DIR", help="the runs folder: every run directory is kept there")
    p.add_argument("--queue", type=count(0), default=4, help="how many predictions may wait behind the running one")
    p.set_defaults(func=cmd_serve)
