"""GET /api/v1/health: is the service up, can it reach its store, what is it running."""

from __future__ import annotations

import functools
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from fastapi import APIRouter, Request

from ..deps import DbDep, RunnerDep

router = APIRouter(tags=["health"])


@functools.cache
def _version() -> str:
    try:
        return version("thermopt")
    except PackageNotFoundError:  # pragma: no cover - running from a checkout without install
        return "unknown"


@router.get("/health")
async def get_health(request: Request, db: DbDep, runner: RunnerDep) -> dict[str, Any]:
    """Liveness and readiness: 200 when the store answers."""
    (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status = 'queued'").fetchone()
    viewer = getattr(request.app.state, "viewer", None)
    return {
        "status": "ok",
        "version": _version(),
        "database": "ok",
        "jobs_running": len(runner.running),
        "jobs_queued": queued,
        "max_workers": runner.max_workers,
        "viewer": None if viewer is None else viewer.url,
    }
