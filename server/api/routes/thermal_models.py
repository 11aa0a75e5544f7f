"""Thermal models (versioned, with identification reports) and measured datasets."""

from __future__ import annotations

import json

from fastapi import APIRouter, Request, status
from fastapi.responses import Response

from thermopt_core.thermal import ThermalModel
from thermopt_core.thermal.identification import ThermalDataset

from ...schemas.thermal_models import (
    DatasetCreate,
    DatasetPublic,
    ThermalModelDetail,
    ThermalModelImport,
    ThermalModelPublic,
)
from ...store import datasets as dstore
from ...store import robots as rstore
from ...store import thermal_models as store
from ..deps import DbDep, PathId, WriteAuth
from ..errors import ApiError

router = APIRouter(tags=["thermal models"])


@router.get("/thermal-models")
async def list_thermal_models(db: DbDep) -> list[ThermalModelPublic]:
    return [ThermalModelPublic(**r) for r in store.list_thermal_models(db)]


@router.get("/thermal-models/{thermal_model_id}", response_model=ThermalModelDetail)
async def get_thermal_model(thermal_model_id: PathId, db: DbDep, request: Request) -> Response:
    """The model and its identification report (parameters with 95 % intervals, residuals)."""
    # A stored version never changes: its JSON (~80 kB with the report) is built once.
    cache: dict[int, bytes] = request.app.state.model_cache
    body = cache.get(thermal_model_id)
    if body is None:
        detail = ThermalModelDetail(**store.get_thermal_model(db, thermal_model_id))
        body = cache[thermal_model_id] = detail.model_dump_json().encode()
    return Response(body, media_type="application/json")


@router.get(
    "/thermal-models/{thermal_model_id}/export",
    response_class=Response,
    responses={200: {"content": {"application/json": {}}}},
)
def export_thermal_model(thermal_model_id: PathId, db: DbDep) -> Response:
    """The ThermalModel JSON file, as ``thermopt identify --save-model`` writes it."""
    row = store.get_thermal_model(db, thermal_model_id)
    name = f"{row['name']}-v{row['version']}.json".replace(" ", "_")
    return Response(
        json.dumps(row["model"], indent=2) + "\n",
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.post("/thermal-models", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
def import_thermal_model(body: ThermalModelImport, db: DbDep) -> ThermalModelDetail:
    """Store a model identified elsewhere as the next version of ``name``."""
    rstore.get_robot(db, body.robot_id)
    try:
        model = ThermalModel.from_dict(body.model)
    except (ValueError, KeyError, TypeError) as exc:
        raise ApiError(422, f"body.model: {exc}", [("body.model", str(exc))]) from None
    if model.n_joints != 6:
        raise ApiError(422, "body.model: the Rx90 has 6 joints", [("body.model.A", "needs 6 columns")])
    model_id = store.add_thermal_model(db, body.name, body.robot_id, model.to_dict())
    return ThermalModelDetail(**store.get_thermal_model(db, model_id))


@router.get("/datasets")
def list_datasets(db: DbDep) -> list[DatasetPublic]:
    return [DatasetPublic(**r) for r in dstore.list_datasets(db)]


@router.get("/datasets/{dataset_id}")
def get_dataset(dataset_id: PathId, db: DbDep) -> dict:
    """The dataset as stored (JSON dataset format)."""
    return dstore.get_dataset(db, dataset_id)


@router.post("/datasets", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
def import_dataset(body: DatasetCreate, db: DbDep) -> DatasetPublic:
    """Import a measured campaign (CSV or JSON, docs/thermal.md); identify it with an identification job."""
    try:
        ds = (
            ThermalDataset.from_csv(body.content)
            if body.format == "csv"
            else ThermalDataset.from_json(body.content)
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise ApiError(422, f"body.content: {exc}", [("body.content", str(exc))]) from None
    if ds.n_joints != 6:
        raise ApiError(
            422, f"body.content: {ds.n_joints} joints; the Rx90 has 6", [("body.content", "6 joints")]
        )
    dataset_id = dstore.add_dataset(db, body.name, ds.to_dict(), ds.n_runs, ds.n_points)
    return DatasetPublic(**dstore.get_dataset(db, dataset_id, full=False))
