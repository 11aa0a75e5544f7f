"""The SQLite store (sqlite-utils, WAL): robots, thermal models, tasks, datasets, jobs, event logs."""

from .database import open_database
from .errors import Conflict, NotFound, StoreError
from .migrations import migrate

__all__ = ["Conflict", "NotFound", "StoreError", "migrate", "open_database"]
