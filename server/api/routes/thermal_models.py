"""Thermal models (versioned, with identification reports) and measured datasets."""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse

from thermopt_core.errors import ThermoptError
from thermopt_core.robot import default_rx90
from thermopt_core.thermal import ThermalModel
from thermopt_core.thermal.identification import ThermalDataset, check_identifiable
from thermopt_core.thermal.plausibility import model_problems

from ...schemas.thermal_models import (
    DatasetCreate,
    DatasetPublic,
    ThermalModelDetail,
    ThermalModelImport,
    ThermalModelPublic,
    provenance_problem,
)
from ...store import datasets as dstore
from ...store import robots as rstore
from ...store import thermal_models as store
from ..deps import PathId, StoreDep, WriteAuth
from ..errors import ApiError
from ..strict_json import StrictJsonRoute

router = APIRouter(tags=["thermal models"], route_class=StrictJsonRoute)

# A large download is paced (256 kiB, then this pause: ~20 MB/s per stream) so that a few of them
# leave the event loop and the 2 cores to the API: /health stays under 100 ms (BENCHMARKS.md).
STREAM_PAUSE_S = 0.0125


@router.get("/thermal-models")
async def list_thermal_models(store_: StoreDep) -> list[ThermalModelPublic]:
    return [ThermalModelPublic(**r) for r in await store_.run(store.list_thermal_models)]


@router.get("/thermal-models/{thermal_model_id}", response_model=ThermalModelDetail)
async def get_thermal_model(thermal_model_id: PathId, store_: StoreDep, request: Request) -> Response:
    """The model and its identification report (parameters with 95 % intervals, residuals)."""
    # A stored version never changes: its JSON (~80 kB with the report) is built once.
    cache: dict[int, bytes] = request.app.state.model_cache
    body = cache.get(thermal_model_id)
    if body is None:
        row = await store_.run(store.get_thermal_model, thermal_model_id)
        body = cache[thermal_model_id] = ThermalModelDetail(**row).model_dump_json().encode()
    return Response(body, media_type="application/json")


@router.get(
    "/thermal-models/{thermal_model_id}/export",
    response_class=Response,
    responses={200: {"content": {"application/json": {}}}},
)
async def export_thermal_model(thermal_model_id: PathId, store_: StoreDep) -> Response:
    """The ThermalModel JSON file, as ``thermopt identify --save-model`` writes it."""
    row = await store_.run(store.get_thermal_model, thermal_model_id)
    name = f"{row['name']}-v{row['version']}.json".replace(" ", "_")
    return Response(
        json.dumps(row["model"], indent=2) + "\n",
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


def _model(body: ThermalModelImport) -> ThermalModel:
    too_large = provenance_problem(body.model.get("provenance"))
    if too_large is not None:
        field = "body.model.provenance"
        raise ApiError(422, f"{field}: {too_large}", [(field, too_large)])
    try:
        model = ThermalModel.from_dict(body.model)
    except (OverflowError, TypeError) as exc:  # pragma: no cover - from_dict names its numbers' faults
        raise ApiError(422, f"body.model: not a thermal model ({exc})", [("body.model", str(exc))]) from None
    except ThermoptError as exc:
        named = re.match(r"^([A-Za-z_]+(?:\[\d+\])*)[.:]", str(exc))  # "A[0][1]: …", "B.unit: …"
        loc = f"body.model.{named.group(1)}" if named else "body.model"
        raise ApiError(422, f"body.model: {exc}", [(loc, str(exc))]) from None
    if model.n_joints != 6:
        raise ApiError(422, "body.model: the Rx90 has 6 joints", [("body.model.A", "needs 6 columns")])
    robot = default_rx90()  # the planner's robot (every job plans with it)
    problems = model_problems(model, robot.peak_torque, robot.velocity_limit)
    if problems:
        raise ApiError(
            422,
            "body.model: not a motor's thermal model: " + "; ".join(f"{f}: {m}" for f, m in problems),
            [(f"body.model.{f}", m) for f, m in problems],
        )
    return model


@router.post("/thermal-models", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
async def import_thermal_model(body: ThermalModelImport, store_: StoreDep) -> ThermalModelDetail:
    """Store a model identified elsewhere as the next version of ``name``."""
    await store_.run(rstore.get_robot, body.robot_id)
    model = await run_in_threadpool(_model, body)

    def write(db) -> dict[str, Any]:
        model_id = store.add_thermal_model(db, body.name, body.robot_id, model.to_dict())
        return store.get_thermal_model(db, model_id)

    return ThermalModelDetail(**await store_.run(write))


@router.get("/datasets")
async def list_datasets(store_: StoreDep) -> list[DatasetPublic]:
    """The stored datasets' names and sizes (never their data: GET one for it)."""
    return [DatasetPublic(**r) for r in await store_.run(dstore.list_datasets)]


@router.get("/datasets/{dataset_id}", responses={200: {"content": {"application/json": {}}}})
async def get_dataset(dataset_id: PathId, store_: StoreDep) -> StreamingResponse:
    """The dataset as stored (JSON dataset format), streamed 1 MiB at a time (never parsed)."""

    def read(db) -> tuple[dict[str, Any], bytes]:
        return dstore.get_dataset(db, dataset_id, full=False), dstore.read_data(db, dataset_id)

    meta, data = await store_.run(read)

    async def body() -> AsyncIterator[bytes]:
        yield json.dumps(meta)[:-1].encode() + b',"data":'
        view = memoryview(data)
        for offset in range(0, len(data), dstore.DATA_CHUNK):
            yield bytes(view[offset : offset + dstore.DATA_CHUNK])
            await asyncio.sleep(STREAM_PAUSE_S)  # other requests between the chunks
        yield b"}"

    return StreamingResponse(body(), media_type="application/json")


def _dataset(body: DatasetCreate) -> ThermalDataset:
    try:
        ds = (
            ThermalDataset.from_csv(body.content)
            if body.format == "csv"
            else ThermalDataset.from_json(body.content)
        )
        if ds.n_joints != 6:
            raise ApiError(
                422, f"body.content: {ds.n_joints} joints; the Rx90 has 6", [("body.content", "6 joints")]
            )
        check_identifiable(ds)  # a dataset no identification can use is refused now, not in a job
    except ThermoptError as exc:
        path = getattr(exc, "path", None)  # the place in a JSON dataset: "runs[3].duration_s"
        if path:
            field, message = f"body.content.{path}", str(exc).removeprefix(f"{path}: ")
            raise ApiError(422, f"{field}: {message}", [(field, message)]) from None
        raise ApiError(422, f"body.content: {exc}", [("body.content", str(exc))]) from None
    return ds


@router.post("/datasets", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
async def import_dataset(body: DatasetCreate, store_: StoreDep) -> DatasetPublic:
    """Import a measured campaign (CSV or JSON, docs/thermal.md); identify it with an identification job."""
    ds = await run_in_threadpool(_dataset, body)
    data = ds.to_dict()

    def write(db) -> dict[str, Any]:
        dataset_id = dstore.add_dataset(db, body.name, data, ds.n_runs, ds.n_points)
        return dstore.get_dataset(db, dataset_id, full=False)

    return DatasetPublic(**await store_.run(write))
