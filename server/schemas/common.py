"""Schemas shared by every resource: problem details (RFC 9457) and pages."""

from __future__ import annotations

from typing import Annotated, Generic, TypeVar

from pydantic import BaseModel, Field

__all__ = ["FieldProblem", "MAX_ID", "NO_CONTROL", "Problem", "Page", "RowId"]

# Ids and log positions: at most 2^53 - 1, the largest integer every JSON parser holds exactly (a
# schema's 2^63 - 1 reads back as 2^63 in a double, beyond SQLite's 64-bit integers). No store
# comes near either.
MAX_ID = 2**53 - 1
NO_CONTROL = r"^[^\x00-\x1f\x7f]*$"  # the pattern of labels and names: no control characters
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
