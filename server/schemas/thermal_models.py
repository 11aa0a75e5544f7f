"""Thermal model and dataset schemas."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["ThermalModelPublic", "ThermalModelDetail", "ThermalModelImport", "DatasetCreate", "DatasetPublic"]


class ThermalModelPublic(BaseModel):
    id: int
    name: str
    version: int
    robot_id: str
    created_at: str
    source_job_id: int | None
    has_report: bool
    provenance: dict[str, Any]
    model: dict[str, Any] = Field(
        description="ThermalModel JSON: A (m×n) K/(N·m)², B (m×n) K/(rad/s)², γ (m) K"
    )


class ThermalModelDetail(ThermalModelPublic):
    report: dict[str, Any] | None = Field(
        None, description="the identification report: parameters with 95 % intervals, R², held-out errors"
    )


class ThermalModelImport(BaseModel):
    """A model identified elsewhere (the ``model`` of an export), stored as a new version of ``name``."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    name: str = Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.\- ]+$")
    robot_id: str = "rx90"
    model: dict[str, Any]


class DatasetCreate(BaseModel):
    """A measured campaign: ``content`` in the CSV or JSON dataset format of docs/thermal.md."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    name: str = Field(min_length=1, max_length=80)
    format: str = Field("csv", pattern="^(csv|json)$")
    content: str = Field(min_length=1)


class DatasetPublic(BaseModel):
    id: int
    name: str
    runs: int
    points: int
    created_at: str
