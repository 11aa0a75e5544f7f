"""Schemas shared by every resource: problem details (RFC 9457) and pages."""

from __future__ import annotations

from typing import Annotated, Generic, TypeVar

from pydantic import BaseModel, Field

__all__ = ["FieldProblem", "MAX_ID", "Problem", "Page", "RowId"]

# SQLite integers are 64-bit signed: a larger id can name no row and must not reach the driver.
MAX_ID = 2**63 - 1
RowId = Annotated[int, Field(ge=1, le=MAX_ID)]

T = TypeVar("T")


class FieldProblem(BaseModel):
    field: str = Field(description="where the problem is, e.g. body.max_cycles or cycle[2].target")
    message: str


class Problem(BaseModel):
    """An error as application/problem+json."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[FieldProblem] = Field(default_factory=list)


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int
