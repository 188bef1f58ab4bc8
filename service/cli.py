"""`metafollower-service` (or `python -m service`): serve, or apply the migrations."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="metafollower-service", description="MetaFollower HTTP service"
    )
    sub = parser.add_subparsers(dest="command")
    serve = sub.add_parser("serve", help="run the API (the default command)")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1)
    sub.add_parser("migrate", help="apply the database migrations (METAFOLLOWER_DATABASE_URL)")
    args = parser.parse_args(argv)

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
