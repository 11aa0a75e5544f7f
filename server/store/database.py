"""Opening the database: one connection per caller, WAL so readers never block the job workers."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import sqlite_utils

__all__ = ["open_database"]


def open_database(
    path: Path | str, *, create: bool = False, busy_timeout_s: float = 10.0
) -> sqlite_utils.Database:
    """A connection to the store at ``path`` in WAL mode, waiting ``busy_timeout_s`` for a lock.

    Each thread or process opens its own: sqlite3 connections are not shared across threads here.
    """
    path = Path(path)
    if create:
        path.parent.mkdir(parents=True, exist_ok=True)
    elif not path.exists():
        raise FileNotFoundError(f"no thermopt database at {path}; start the server once to create it")
    conn = sqlite3.connect(str(path), timeout=busy_timeout_s, isolation_level=None, check_same_thread=False)
    db = sqlite_utils.Database(conn)
    db.execute("PRAGMA journal_mode=WAL")
    # NORMAL in WAL mode: a power cut may lose the last commits but never corrupts the file.
    db.execute("PRAGMA synchronous=NORMAL")
    db.execute("PRAGMA foreign_keys=ON")
    return db
