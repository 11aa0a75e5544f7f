"""Robots: the Rx90 of the cell, its URDF and parameters."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ...schemas.robots import RobotPublic
from ...store import robots as store
from ..deps import DbDep

router = APIRouter(prefix="/robots", tags=["robots"])


def _public(r: dict) -> RobotPublic:
    return RobotPublic(**{k: r[k] for k in RobotPublic.model_fields})


@router.get("")
async def list_robots(db: DbDep) -> list[RobotPublic]:
    return [_public(r) for r in store.list_robots(db)]


@router.get("/{robot_id}")
async def get_robot(robot_id: str, db: DbDep) -> RobotPublic:
    return _public(store.get_robot(db, robot_id))


@router.get(
    "/{robot_id}/urdf", response_class=Response, responses={200: {"content": {"application/xml": {}}}}
)
def get_robot_urdf(robot_id: str, db: DbDep) -> Response:
    """The URDF the dynamics and the 3D view load."""
    return Response(store.get_robot(db, robot_id)["urdf"], media_type="application/xml")
