"""Task schemas: the definition is thermopt_core's task JSON (docs/tasks.md), validated by the core."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from .common import FieldProblem

__all__ = ["TaskPublic", "TaskValidation"]


class TaskPublic(BaseModel):
    id: int
    name: str
    builtin: bool
    revision: int
    created_at: str
    updated_at: str
    definition: dict[str, Any]
    motions: int = Field(description="motions in the cycle")


class TaskValidation(BaseModel):
    valid: bool
    problems: list[FieldProblem]
    motions: int | None = None
    nominal_cycle_time_s: float | None = Field(None, description="predicted by the planner's models")
