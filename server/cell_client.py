"""A supervisory system for an external-cell job, playing the cell with the simulator over HTTP.

What a real cell's integration does, with :class:`~thermopt_core.cell.SimulatedCell` in place of
the robot: poll ``GET /api/v1/jobs/{id}/cell/next-cycle``, run the commanded cycle, post the
measurement to ``POST /api/v1/jobs/{id}/cell/measurements``, until the job ends::

    python -m server.cell_client --url http://127.0.0.1:8000 --job 7 --task simple --seed 0
"""

from __future__ import annotations

import argparse
import sys
import time

import httpx

from thermopt_core.cell import CycleCommand, MotionCommand, SimulatedCell, load_task
from thermopt_core.thermal import ThermalModel

__all__ = ["play_cell", "measurement_body"]

TERMINAL = {"succeeded", "failed", "cancelled", "interrupted"}


def measurement_body(cycle_index: int, m) -> dict:
    """The JSON body of a measured cycle: t (N,) s; q, qd, torque (N, 6)."""
    return {
        "cycle_index": cycle_index,
        "cycle_time_s": m.cycle_time_s,
        "t_s": m.t.tolist(),
        "q_rad": m.q.tolist(),
        "qd_rad_s": m.qd.tolist(),
        "torque_nm": m.torque.tolist(),
        "motion_durations_s": list(m.motion_durations_s),
        "segments": [
            {
                "kind": g.kind,
                "label": g.label,
                "start_s": g.start_s,
                "end_s": g.end_s,
                "motion_index": g.motion_index,
            }
            for g in m.segments
        ],
    }


def play_cell(
    url: str,
    job_id: int,
    seed: int = 0,
    token: str | None = None,
    poll_s: float = 0.05,
    timeout_s: float = 600,
) -> int:
    """Run every cycle the job asks for on a simulated cell; returns the number of cycles played."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    played = 0
    cell = None
    deadline = time.monotonic() + timeout_s
    with httpx.Client(base_url=url, headers=headers, timeout=60.0) as client:
        job = client.get(f"/api/v1/jobs/{job_id}")
        job.raise_for_status()
        while time.monotonic() < deadline:
            r = client.get(f"/api/v1/jobs/{job_id}/cell/next-cycle")
            r.raise_for_status()
            if r.status_code == 204:
                if r.headers.get("x-job-status") in TERMINAL:
                    return played
                time.sleep(poll_s)
                continue
            req = r.json()
            if cell is None:
                # The cell's controller plans spline commands with the job's thermal model and T_max
                # (their resources are seconds of budget over those limits; review 17b: with a
                # t_max_c override the newest stored model's T_max 80 ran other splines).
                task = load_task(req["task"])
                cell = SimulatedCell(
                    task, thermal_model=ThermalModel.from_dict(req["thermal_model"]), seed=seed
                )
            command = CycleCommand(motions=tuple(MotionCommand(**m) for m in req["motions"]))
            m = cell.execute(command)
            post = client.post(
                f"/api/v1/jobs/{job_id}/cell/measurements", json=measurement_body(req["cycle_index"], m)
            )
            post.raise_for_status()
            played += 1
    raise TimeoutError(f"job {job_id} still running after {timeout_s} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m server.cell_client", description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="http://127.0.0.1:8000")
    p.add_argument("--job", type=int, required=True, help="the external-cell job to serve")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated cell")
    p.add_argument("--token", default=None, help="bearer token (THERMOPT_API_TOKEN of the server)")
    args = p.parse_args(argv)
    n = play_cell(args.url, args.job, args.seed, args.token)
    print(f"played {n} cycles of job {args.job}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
