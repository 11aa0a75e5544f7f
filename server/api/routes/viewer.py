"""The 3D view of the robot (viser, on its own port): where it is, and what it replays."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, ConfigDict, Field

from ...schemas.common import RowId
from ...store import jobs as store
from ...store.errors import NotFound
from ..deps import StoreDep, WriteAuth
from ..errors import ApiError
from ..strict_json import StrictJsonRoute

router = APIRouter(prefix="/viewer", tags=["viewer"], route_class=StrictJsonRoute)


class ReplayRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    job_id: RowId = Field(description="an optimisation job with stored traces")


def _url(request: Request) -> str | None:
    viewer = request.app.state.viewer
    if viewer is None:
        return None
    public = request.app.state.settings.viewer_public_url
    return public or viewer.url


@router.get("")
def get_viewer(request: Request) -> dict[str, Any]:
    """Whether the 3D view runs, and the URL to embed (an iframe)."""
    viewer = request.app.state.viewer
    return {"enabled": viewer is not None, "url": _url(request)}


@router.post("/replay", dependencies=[WriteAuth])
async def replay_job(body: ReplayRequest, request: Request, store_: StoreDep) -> dict[str, Any]:
    """Load the nominal and best cycles of a job into the 3D view (choose and play them there)."""
    viewer = request.app.state.viewer
    if viewer is None:
        raise ApiError(
            409, "the 3D viewer is not running (THERMOPT_VIEWER_ENABLED)", [("viewer", "disabled")]
        )

    def read(db) -> dict[str, str | None]:
        try:
            store.get_job(db, body.job_id, public=True)
        except NotFound:  # only a missing job is the request's fault; a failing store is a 503
            raise ApiError(
                422, f"body.job_id: job {body.job_id} not found", [("body.job_id", "not found")]
            ) from None
        return {name: store.get_artifact(db, body.job_id, f"trace:{name}") for name in ("nominal", "best")}

    traces = await store_.run(read)
    from ...viewer import Trajectory

    loaded = {}
    for name, data in traces.items():
        if data is None:
            continue
        tr = json.loads(data)
        label = f"{name} (cycle {tr['cycle']}, t_c {tr['cycle_time_s']:.3f} s)"
        loaded[name] = Trajectory.from_samples(tr["t_s"], tr["q_rad"], label)
    if not loaded:
        raise ApiError(409, f"job {body.job_id} has no stored cycle yet", [("body.job_id", "no traces")])
    viewer.load_trajectories(loaded)
    return {"job_id": body.job_id, "loaded": sorted(loaded), "url": _url(request)}
