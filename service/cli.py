"""`metafollower-service` (or `python -m service`): serve, run jobs, or apply the migrations."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="metafollower-service", description="MetaFollower HTTP service"
    )
    sub = parser.add_subparsers(dest="command")
    serve = sub.add_parser("serve", help="run the API (the default command)")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1)
    sub.add_parser("migrate", help="apply the database migrations (METAFOLLOWER_DATABASE_URL)")
    worker = sub.add_parser(
        "worker", help="run jobs from the broker (METAFOLLOWER_BROKER_URL), answer no HTTP"
    )
    worker.add_argument(
        "--queues",
        nargs="+",
        choices=["jobs", "fleet", "train"],
        help="consume only these (default: all three)",
    )
    worker.add_argument("--threads", type=int, default=1, help="jobs at once (1: one core)")
    worker.add_argument("--metrics-port", type=int, help="serve Prometheus metrics on this port")
    worker.add_argument(
        "--grace", type=float, default=60.0, help="seconds to finish the job at hand on SIGTERM"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    if args.command == "worker":
        from service.config import get_settings
        from service.jobs.worker import run

        return run(
            get_settings(),
            queues=args.queues,
            threads=args.threads,
            metrics_port=args.metrics_port,
            grace_s=args.grace,
        )

    if args.command == "migrate":
        from service.config import get_settings
        from service.db import upgrade

        upgrade(get_settings().database_url)
        print("database at head")
        return 0
    import uvicorn

    host, port, workers = (
        (args.host, args.port, args.workers) if args.command == "serve" else ("127.0.0.1", 8000, 1)
    )
    uvicorn.run(
        "service.main:app", host=host, port=port, workers=workers, log_config=None, access_log=False
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
