"""Thermal model and dataset schemas."""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "PROVENANCE_MAX_BYTES",
    "PROVENANCE_MAX_DEPTH",
    "PROVENANCE_MAX_STRING",
    "DatasetCreate",
    "DatasetPublic",
    "ThermalModelDetail",
    "ThermalModelImport",
    "ThermalModelPublic",
    "provenance_problem",
]

# Bounds of an imported model's provenance: a record of where the model came from, not a store of
# data. What thermopt writes there (identify's dataset, runs, date, method, identified_max_c and
# fit_r2, the default model's robot/payload/plant notes and identification summary, an attached
# transient model) is about 1 kB, 4 kB with the transient part, 6 levels deep, its longest string
# 114 characters (the shipped model): the bounds leave 16x that or more.
PROVENANCE_MAX_BYTES = 64 * 1024  # of its JSON (UTF-8)
PROVENANCE_MAX_DEPTH = 16  # objects and lists inside one another, the provenance itself counted
PROVENANCE_MAX_STRING = 2000  # characters of any key or string value


def provenance_problem(provenance: Any) -> str | None:
    """Why ``provenance`` is too large to be one (its size, depth or a string), or None."""
    if not isinstance(provenance, dict | list):
        return None  # not an object: ThermalModel.from_dict says so
    stack: list[tuple[Any, str, int]] = [(provenance, "", 1)]
    while stack:  # depth first, without recursion
        value, path, depth = stack.pop()
        if depth > PROVENANCE_MAX_DEPTH:
            return f"nested more than {PROVENANCE_MAX_DEPTH} levels deep (at provenance{path})"
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            where = f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key[:40]}"
            if isinstance(key, str) and len(key) > PROVENANCE_MAX_STRING:
                return f"a key of {len(key)} characters (at most {PROVENANCE_MAX_STRING})"
            if isinstance(item, str) and len(item) > PROVENANCE_MAX_STRING:
                return (
                    f"provenance{where} is a string of {len(item)} characters;"
                    f" a provenance string is at most {PROVENANCE_MAX_STRING}"
                )
            if isinstance(item, dict | list):
                stack.append((item, where, depth + 1))
    size = len(json.dumps(provenance, ensure_ascii=False, allow_nan=True).encode())  # depth bounded now
    if size > PROVENANCE_MAX_BYTES:
        return (
            f"its JSON is {size} bytes; a provenance records where the model came from in at most"
            f" {PROVENANCE_MAX_BYTES} bytes (64 KiB): keep data elsewhere"
        )
    return None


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
    model: dict[str, Any] = Field(
        description="the ThermalModel JSON of an export; its provenance is at most 64 KiB of JSON,"
        " 16 levels deep, strings of 2000 characters"
    )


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
