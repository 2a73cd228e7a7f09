"""The ``trackplan`` command: ``serve``, ``plan``, ``simulate`` and ``store copy``.

``plan`` and ``simulate`` read a request JSON (a file, or ``-`` for stdin), print the response
JSON on stdout and exit 0; on failure they print the RFC 9457 problem document on stderr and
exit 1 (2 for usage errors, as argparse does). ``plan`` answers the ``plan_id`` the service
would store the plan under (it stores nothing) and can also write the plan as a VDA 5050
order (``--vda5050``) and its samples as CSV (``--csv``). ``store copy SRC DST`` copies a
store's maps and plans into another (SQLite files or PostgreSQL URLs, idempotently:
:mod:`trackplan.app.stores.copy`); it prints one line per table and exits 0, or prints the
error on stderr and exits 1. A URL's password is never printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from trackplan import __version__


def _read_request(source: str) -> object:
    text = sys.stdin.read() if source == "-" else Path(source).read_text(encoding="utf-8")
    return json.loads(text)


def _print_problem(exc: BaseException) -> int:
    from trackplan.app.errors import problem_for

    status, body = problem_for(exc)
    print(json.dumps(body, indent=2), file=sys.stderr)
    return 1


def _plot_or_explain(draw, path: str) -> None:
    from trackplan.app.plot import PlottingUnavailable

    try:
        draw(path)
    except PlottingUnavailable as exc:
        print(str(exc), file=sys.stderr)
        raise SystemExit(3) from exc


def _cmd_plan(args: argparse.Namespace) -> int:
    from trackplan.app import plan_store, schemas, service

    try:
        request = schemas.PlanRequest.model_validate(_read_request(args.request))
        problem, plan = service.plan_request(request, store=service.cli_store())
        canonical = plan_store.canonical_request(request)
        # The id the service would store it under; the CLI stores nothing.
        plan_id = plan_store.plan_key(canonical)
        response = schemas.plan_response(plan, plan_id=plan_id)
        parts = plan_store.response_parts(response)
        full = json.loads(plan_store.assemble(plan_id, parts))
        if args.vda5050:
            order = service.vda5050_order(
                canonical, full, version=args.vda5050_version,
                map_id=plan_store.map_id_of(request, problem), order_id=plan_id)
            Path(args.vda5050).write_text(json.dumps(order, indent=1), encoding="utf-8")
        if args.csv:
            Path(args.csv).write_text(service.trajectory_csv(full), encoding="utf-8",
                                      newline="")
    except Exception as exc:  # every failure becomes a problem document
        return _print_problem(service.cli_map_not_found(exc))
    print(plan_store.assemble(plan_id, parts, request.options.include).decode())
    if args.plot:
        from trackplan.app.plot import plot_plan

        _plot_or_explain(lambda p: plot_plan(problem, plan, p), args.plot)
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from trackplan.app import schemas, service

    try:
        request = schemas.SimulationRequest.model_validate(_read_request(args.request))
        reference, result = service.simulate_request(request)
        response = schemas.simulation_response(result)
    except Exception as exc:
        return _print_problem(exc)
    print(response.model_dump_json(indent=None))
    if args.plot:
        from trackplan.app.plot import plot_simulation

        _plot_or_explain(lambda p: plot_simulation(reference, result, p), args.plot)
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    """Run the service until SIGTERM (or Ctrl-C). After SIGTERM the exit status is 0 when the
    drain ended with no job left, 1 when jobs had to be killed."""
    import signal

    import uvicorn

    from trackplan.app.main import create_app
    from trackplan.app.settings import get_settings

    class Server(uvicorn.Server):
        # uvicorn re-raises a caught SIGTERM once it has shut down (exit status 143); here a
        # SIGTERM is the normal way to stop, and the drain decides the status.
        def handle_exit(self, sig: int, frame) -> None:
            if sig == signal.SIGTERM:
                self.should_exit = True
                return
            super().handle_exit(sig, frame)

    settings = get_settings()
    app = create_app(settings)
    config = uvicorn.Config(
        app,
        host=args.host,
        port=args.port,
        log_level=settings.log_level.lower(),
        timeout_graceful_shutdown=settings.graceful_shutdown_timeout,
    )
    Server(config).run()
    return 0 if app.state.service.clean_shutdown is not False else 1


def _cmd_store_copy(args: argparse.Namespace) -> int:
    from trackplan.app.service import redact_url
    from trackplan.app.stores.copy import copy_store

    src, dst = redact_url(args.src), redact_url(args.dst)
    try:
        report = copy_store(args.src, args.dst)
    except Exception as exc:
        # The message may hold a URL (psycopg's errors name the host, never the password);
        # redact the two we were given in any case.
        text = str(exc).replace(args.src, src).replace(args.dst, dst)
        print(f"trackplan store copy: {type(exc).__name__}: {text}", file=sys.stderr)
        return 1
    print(f"copied {src} -> {dst}")
    for line in report.lines():
        print(line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trackplan",
        description="Trackable trajectory planning for differential-drive robots.",
    )
    parser.add_argument("--version", action="version", version=f"trackplan {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    serve = sub.add_parser("serve", help="run the HTTP service")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.set_defaults(func=_cmd_serve)

    plan = sub.add_parser("plan", help="plan a trajectory from a PlanRequest JSON")
    plan.add_argument("request", help="PlanRequest JSON file, or - for stdin")
    plan.add_argument("--plot", metavar="FILE.png", help="also draw the plan (needs [plot])")
    plan.add_argument("--vda5050", metavar="ORDER.json",
                      help="also write the plan as a VDA 5050 order")
    plan.add_argument("--vda5050-version", choices=("2.0.0", "2.1.0", "3.0.0"),
                      default="2.1.0", help="the order's VDA 5050 version (default 2.1.0)")
    plan.add_argument("--csv", metavar="FILE.csv", help="also write the samples as CSV")
    plan.set_defaults(func=_cmd_plan)

    simulate = sub.add_parser("simulate", help="replay a trajectory with the tracking controller")
    simulate.add_argument("request", help="SimulationRequest JSON file, or - for stdin")
    simulate.add_argument("--plot", metavar="FILE.png", help="also draw the run (needs [plot])")
    simulate.set_defaults(func=_cmd_simulate)

    store = sub.add_parser("store", help="maintain a store (TRACKPLAN_DB: file or URL)")
    store_sub = store.add_subparsers(dest="store_command", metavar="STORE_COMMAND")
    copy = store_sub.add_parser(
        "copy", help="copy maps and plans from SRC into DST (idempotent; ids preserved)",
        description="Copy every map and plan (every tenant's) from the store SRC into DST. "
                    "Each is an SQLite file or a postgresql:// URL. Rows already in DST are "
                    "left alone, so running it again changes nothing.")
    copy.add_argument("src", metavar="SRC", help="the store to read (must exist)")
    copy.add_argument("dst", metavar="DST", help="the store to write (created if missing)")
    copy.set_defaults(func=_cmd_store_copy)
    store.set_defaults(func=lambda _args: (store.print_help(), 2)[1])
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
