"""Robots: the Rx90 of the cell, its URDF and parameters."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from ...schemas.robots import RobotPublic
from ...store import robots as store
from ..deps import StoreDep
from ..strict_json import StrictJsonRoute

router = APIRouter(prefix="/robots", tags=["robots"], route_class=StrictJsonRoute)


def _public(r: dict) -> RobotPublic:
    return RobotPublic(**{k: r[k] for k in RobotPublic.model_fields})


@router.get("")
async def list_robots(store_: StoreDep) -> list[RobotPublic]:
    return [_public(r) for r in await store_.run(store.list_robots)]


@router.get("/{robot_id}")
async def get_robot(robot_id: str, store_: StoreDep) -> RobotPublic:
    return _public(await store_.run(store.get_robot, robot_id))


@router.get(
    "/{robot_id}/urdf", response_class=Response, responses={200: {"content": {"application/xml": {}}}}
)
async def get_robot_urdf(robot_id: str, store_: StoreDep) -> Response:
    """The URDF the dynamics and the 3D view load."""
    urdf = await store_.run(lambda db: store.get_robot(db, robot_id, urdf=True)["urdf"])
    return Response(urdf, media_type="application/xml")
