"""Typed store errors that say what to do; the API maps them to 404 / 409 / 503 / 507."""

from __future__ import annotations

import errno

__all__ = [
    "Conflict",
    "NotFound",
    "PreconditionFailed",
    "StoreError",
    "StoreFull",
    "StoreUnavailable",
    "Superseded",
    "is_busy",
    "is_disk_full",
    "store_fault",
]


class StoreError(Exception):
    """Base class of the store's errors; ``field`` names what the caller should change."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class NotFound(StoreError):
    """No row with that id: list the collection to find a valid one."""


class Conflict(StoreError):
    """The request contradicts what is stored (a duplicate name, a read-only row, a finished job)."""


class PreconditionFailed(StoreError):
    """A conditional write (``If-Match``) whose precondition no longer holds: the row changed since."""

    def __init__(self, message: str, field: str | None = None, etag: str | None = None) -> None:
        super().__init__(message, field)
        self.etag = etag


class Superseded(StoreError):
    """A worker wrote for an attempt of a job that is no longer current (the job was restarted)."""


class StoreUnavailable(StoreError):
    """The store did not answer in time (locked by a writer, a frozen or failing disk): retry later."""


class StoreFull(StoreError):
    """The store's disk is full (SQLITE_FULL / ENOSPC): nothing more can be written until space is freed."""


# Primary result codes (https://sqlite.org/rescode.html); extended codes keep them in the low byte.
SQLITE_BUSY, SQLITE_LOCKED, SQLITE_READONLY, SQLITE_IOERR, SQLITE_FULL, SQLITE_CANTOPEN = 5, 6, 8, 10, 13, 14


def _code(exc: BaseException) -> int | None:
    code = getattr(exc, "sqlite_errorcode", None)
    return None if code is None else int(code) & 0xFF


def is_busy(exc: BaseException) -> bool:
    """A lock held by another connection (SQLITE_BUSY / SQLITE_LOCKED): waiting may help."""
    return _code(exc) in (SQLITE_BUSY, SQLITE_LOCKED)


def store_fault(exc: BaseException) -> StoreError | None:
    """The typed error for an sqlite3 / OS error the operator, not the request, must fix; None for a bug."""
    code = _code(exc)
    if code in (SQLITE_BUSY, SQLITE_LOCKED):
        return StoreUnavailable("the store is locked by another writer; retry shortly")
    if code == SQLITE_FULL or (isinstance(exc, OSError) and exc.errno == errno.ENOSPC):
        return StoreFull("the store's disk is full (SQLITE_FULL); free space in THERMOPT_DATA_DIR")
    if code == SQLITE_READONLY or (isinstance(exc, OSError) and exc.errno == errno.EROFS):
        return StoreUnavailable("the store is read-only (SQLITE_READONLY); check THERMOPT_DATA_DIR")
    if code in (SQLITE_IOERR, SQLITE_CANTOPEN):
        name = getattr(exc, "sqlite_errorname", "SQLITE_IOERR")
        return StoreUnavailable(f"the store's disk failed an I/O ({name}); retry, or check the disk")
    return None


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(store_fault(exc), StoreFull)
