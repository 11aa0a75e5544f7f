"""Robot schemas."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

__all__ = ["RobotPublic"]


class RobotPublic(BaseModel):
    id: str
    name: str
    description: str
    parameters: dict[str, Any]
    created_at: str
