"""Dependencies of the routes: settings, a store connection per request, the job runner, auth."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated

import sqlite_utils
from fastapi import Depends, Path, Query, Request

from ..jobs import JobRunner
from ..schemas.common import MAX_ID
from ..settings import Settings
from ..store.database import open_database
from .errors import ApiError

__all__ = ["SettingsDep", "DbDep", "RunnerDep", "require_write_token", "WriteAuth", "PathId", "Position"]

# Ids in paths and log positions in queries: bounded like SQLite's 64-bit integers.
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
Position = Annotated[int, Query(ge=0, le=MAX_ID, description="return events after this position")]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_db(request: Request) -> Iterator[sqlite_utils.Database]:
    db = open_database(request.app.state.settings.database_path)
    try:
        yield db
    finally:
        db.close()


def get_runner(request: Request) -> JobRunner:
    return request.app.state.runner


SettingsDep = Annotated[Settings, Depends(get_settings)]
DbDep = Annotated[sqlite_utils.Database, Depends(get_db)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]


def require_write_token(request: Request) -> None:
    """With THERMOPT_API_TOKEN set, a write needs ``Authorization: Bearer <token>``."""
    token = request.app.state.settings.api_token
    if not token:
        return
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
        raise ApiError(
            401,
            "Authorization: this server requires 'Authorization: Bearer <token>' for writes "
            "(THERMOPT_API_TOKEN)",
            [("header.Authorization", "missing or wrong bearer token")],
            headers={"WWW-Authenticate": 'Bearer realm="thermopt"'},
        )


WriteAuth = Depends(require_write_token)
