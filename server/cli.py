"""``thermopt serve``: the web service (registered with the core CLI through an entry point)."""

from __future__ import annotations

import argparse
import os

__all__ = ["register", "serve"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="the web service: dashboard, REST API and jobs (settings: THERMOPT_* variables, README)",
    )
    p.add_argument("--host", default=None, help="bind address (THERMOPT_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (THERMOPT_PORT, default 8000)")
    p.add_argument("--data-dir", default=None, help="data directory (THERMOPT_DATA_DIR, default ./data)")
    p.set_defaults(func=serve)


def serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from thermopt_core.cli import UsageError

    from .app import create_app
    from .settings import Settings

    overrides = {
        k: v for k, v in (("host", args.host), ("port", args.port), ("data_dir", args.data_dir)) if v
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = "THERMOPT_" + str(err["loc"][0]).upper() if err.get("loc") else "settings"
        raise UsageError(f"{field}: {err['msg']}") from None
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    print(
        f"thermopt: dashboard on http://{settings.host}:{settings.port}/ (data in {settings.data_dir})",
        flush=True,
    )
    # One worker: the job runner and the store's writers live in this one process.
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        workers=1,
        log_level=settings.log_level,
        # Event streams never end by themselves: without a bound a stop waits for every browser.
        timeout_graceful_shutdown=5,
    )
    return 0
