"""Loaded by the fleet test's Dask workers (``dask worker --preload``): no SQLite file opens there.

The store belongs to the server; a worker that tried to open one would fail its job loudly.
"""

import sqlite3


def _refuse(*args, **kwargs):
    raise PermissionError(f"a fleet worker tried to open SQLite: {args!r}")


sqlite3.connect = _refuse
