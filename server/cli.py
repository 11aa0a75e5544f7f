"""``thermopt serve``: the web service (registered with the core CLI through an entry point)."""

from __future__ import annotations

import argparse
import os
import sqlite3
import sys

__all__ = ["register", "serve", "store_problem"]


def _read_only(path) -> bool:
    try:
        return bool(os.statvfs(path).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def store_problem(settings) -> str | None:
    """Why the store cannot be used (read-only, not writable, not a database), or None.

    Checked before the server starts, so a bad data directory is one line and exit 2, not a traceback.
    """
    from .app import prepare_store
    from .store.errors import store_fault

    where = f"THERMOPT_DATA_DIR={settings.data_dir}"
    try:
        prepare_store(settings)
    except PermissionError as exc:
        return f"{where}: not writable ({exc.strerror}: {exc.filename})"
    except (sqlite3.Error, OSError) as exc:
        if _read_only(settings.data_dir):
            return f"{where}: the store is on a read-only file system; the service needs to write there"
        fault = store_fault(exc)
        if fault is not None:
            return f"{where}: {fault}"
        return f"{where}: the store cannot be opened ({type(exc).__name__}: {exc})"
    return None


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
    problem = store_problem(settings)
    if problem is not None:
        print(f"thermopt serve: error: {problem}", file=sys.stderr, flush=True)
        return 2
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
