"""Typed store errors that say what to do; the API maps them to 404 / 409."""

from __future__ import annotations

__all__ = ["StoreError", "NotFound", "Conflict", "Superseded"]


class StoreError(Exception):
    """Base class of the store's errors; ``field`` names what the caller should change."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class NotFound(StoreError):
    """No row with that id: list the collection to find a valid one."""


class Conflict(StoreError):
    """The request contradicts what is stored (a duplicate name, a read-only row, a finished job)."""


class Superseded(StoreError):
    """A worker wrote for an attempt of a job that is no longer current (the job was restarted)."""
