"""Write transactions that take the write lock up front (``BEGIN IMMEDIATE``).

A deferred transaction that reads, then writes, can fail with SQLITE_BUSY without waiting when
another process wrote in between; taking the lock first makes concurrent writers queue on the
busy timeout instead.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime

import sqlite_utils

__all__ = ["write_transaction", "utc_now"]


@contextmanager
def write_transaction(db: sqlite_utils.Database) -> Iterator[sqlite_utils.Database]:
    db.execute("BEGIN IMMEDIATE")
    try:
        yield db
    except BaseException:
        if db.conn.in_transaction:  # SQLITE_FULL and some I/O errors roll back by themselves
            db.execute("ROLLBACK")
        raise
    else:
        db.execute("COMMIT")


def utc_now() -> str:
    """An ISO-8601 UTC timestamp with milliseconds (sorts as text)."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
