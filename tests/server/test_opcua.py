"""The OPC UA server: a monitor job's state read by asyncua's own client."""

import asyncio
import time

import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app

from .conftest import free_port, wait_for_job

asyncua = pytest.importorskip("asyncua")


async def _read(endpoint: str) -> dict:
    async with asyncua.Client(url=endpoint) as client:
        ns = await client.get_namespace_index("urn:thermopt")
        obj = await client.nodes.objects.get_child([f"{ns}:Thermopt"])
        out = {}
        for name in (
            "CellStatus",
            "RunningJob",
            "RunningJobKind",
            "Progress",
            "BestCycleTime",
            "PredictedTemperatures",
            "Alarms",
        ):
            out[name] = await (await obj.get_child([f"{ns}:{name}"])).read_value()
        return out


def test_opcua_nodes_show_the_monitor_job(tmp_path):
    endpoint = f"opc.tcp://127.0.0.1:{free_port()}/thermopt/"
    settings = Settings(
        data_dir=tmp_path / "data", viewer_enabled=False, max_workers=1, opcua_endpoint=endpoint
    )
    with TestClient(create_app(settings)) as client:
        idle = asyncio.run(_read(endpoint))
        assert idle["CellStatus"] == "idle" and idle["RunningJob"] == 0
        body = {"kind": "monitor", "task_id": 1, "hours": 0.3, "t_max_c": 50.0}
        job_id = client.post("/api/v1/jobs", json=body).json()["id"]
        assert wait_for_job(client, job_id)["status"] == "succeeded"
        alarms = client.get(f"/api/v1/jobs/{job_id}/alarms").json()["alarms"]
        # The bridge polls the store every second.
        seen = asyncio.run(_read(endpoint))
        for _ in range(20):
            if seen["RunningJob"] == job_id and seen["CellStatus"] == "succeeded":
                break
            time.sleep(0.5)
            seen = asyncio.run(_read(endpoint))
    assert seen["RunningJob"] == job_id and seen["RunningJobKind"] == "monitor"
    assert seen["CellStatus"] == "succeeded" and seen["Progress"] == pytest.approx(1.0)
    assert len(seen["PredictedTemperatures"]) == 6
    assert seen["Alarms"] == [a["message"] for a in alarms][-20:] and seen["Alarms"]


def test_opcua_is_off_by_default(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False)
    assert settings.opcua_endpoint is None
    with TestClient(create_app(settings)) as client:
        assert client.app.state.opcua is None
