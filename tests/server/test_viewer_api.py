"""The 3D view through the API: the server starts viser and replays a job's nominal and best cycles."""

from __future__ import annotations

import httpx
import numpy as np
from fastapi.testclient import TestClient

from server import Settings, create_app

from .conftest import wait_for_job


def test_viewer_replays_a_jobs_cycles(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=True, viewer_port=0)
    with TestClient(create_app(settings)) as client:
        info = client.get("/api/v1/viewer").json()
        assert info["enabled"] and info["url"].startswith("http://127.0.0.1:")
        assert httpx.get(info["url"], timeout=10).status_code == 200
        r = client.post("/api/v1/viewer/replay", json={"job_id": 1})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.job_id"
        job = client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 6}).json()
        wait_for_job(client, job["id"])
        r = client.post("/api/v1/viewer/replay", json={"job_id": job["id"]})
        assert r.status_code == 200, r.text
        assert r.json()["loaded"] == ["best", "nominal"]
        viewer = client.app.state.viewer
        assert set(viewer.trajectory_names) == {"best", "nominal"}
        traj = client.get(f"/api/v1/jobs/{job['id']}/trajectories").json()
        viewer.select("nominal")
        viewer.seek(1.0)
        expected = [
            np.interp(1.0, traj["nominal"]["t_s"], np.asarray(traj["nominal"]["q_rad"])[:, j])
            for j in range(6)
        ]
        np.testing.assert_allclose(viewer.current_configuration(), expected, atol=1e-9)


def test_viewer_disabled_is_reported(client: TestClient):
    assert client.get("/api/v1/viewer").json() == {"enabled": False, "url": None}
    r = client.post("/api/v1/viewer/replay", json={"job_id": 1})
    assert r.status_code == 409
