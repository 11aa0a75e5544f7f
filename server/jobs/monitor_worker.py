"""The worker side of a monitor job: steps a ProductionMonitor, logs samples, alarms, re-optimisations."""

from __future__ import annotations

import json
import time
from typing import Any

from thermopt_core.cell import load_task
from thermopt_core.cell.ambient import AmbientProfile, AmbientRamp
from thermopt_core.monitor import MonitorConfig, SettingsExport, build_monitor, summarize
from thermopt_core.thermal.model import ThermalModel

from ..store import jobs as jobstore
from .worker import jsonable

SAMPLE_EVERY = 5  # monitor steps (of 60 s of production) per logged sample


def _spec_monitor(spec: dict[str, Any]):
    task = load_task(spec["task"])
    thermal = ThermalModel.from_dict(spec["thermal_model"])
    if spec.get("t_max_c") is not None:
        thermal = thermal.with_limits(t_max_c=spec["t_max_c"])
    settings = None if spec.get("settings") is None else SettingsExport.from_dict(spec["settings"])
    ramps = ()
    if spec.get("ambient_ramp_k"):
        ramps = (
            AmbientRamp(
                delta_k=spec["ambient_ramp_k"], start_h=spec["ramp_start_h"], duration_h=spec["ramp_hours"]
            ),
        )
    ambient = AmbientProfile(base_c=spec["ambient_c"], ramps=ramps)
    config = MonitorConfig(
        hours=spec["hours"],
        margin_k=spec["margin_k"],
        reoptimise=spec["reoptimise"],
        # Jobs stored before the field existed ran on the estimate alone.
        alarm_confidence=spec.get("alarm_confidence", 0.5),
    )
    return build_monitor(task, settings, ambient, config, seed=int(spec["seed"]), thermal=thermal)


def run_monitor(job) -> None:
    """Run the job to its end (a restart begins again from cold: production is not checkpointed)."""
    mon = _spec_monitor(job.spec)
    meta = {
        "task": mon.cell.task.name,
        "point_names": list(mon.thermal.point_names),
        "t_max_c": mon.thermal.t_max_c.tolist(),
        "hours": mon.config.hours,
        "time_constants_h": (mon.transient.tau_s / 3600).tolist(),
    }
    if job.has_meta():
        # An earlier attempt's samples stay in the history; say where this run's begin (t = 0 h).
        meta["restart"] = {
            "attempt": job.attempt,
            "note": "the server restarted: this attempt runs the production again from t = 0 h; the "
            "samples before this event are the earlier attempt's",
        }
        # (an event stating a progress sets the job's: the earlier attempt's would stand until the
        # first sample of this one)
        meta["progress"] = 0.0
    job.event("meta", meta)
    seen_request = 0
    steps = 0
    while not mon.done:
        if job.orphaned() or job.superseded():
            return
        if job.cancelled():
            job.finish("cancelled", "cancelled by request", result=jsonable(summarize(mon)))
            return
        requests = jobstore.events_after(job.db, job.job_id, seen_request, limit=100, kind="request")
        for r in requests:
            seen_request = r["seq"]
            if json.loads(r["data"]).get("action") == "reoptimise":
                mon.reoptimise_requested = True
        n_reopt = len(mon.history.reoptimisations)
        t0 = time.monotonic()
        raised = mon.step()
        steps += 1
        for a in raised:
            job.event("alarm", a.to_dict())
        for rec in mon.history.reoptimisations[n_reopt:]:
            job.event("reoptimisation", rec.to_dict())
        if steps % SAMPLE_EVERY == 0 or raised or mon.done:
            job.event(
                "monitor",
                mon.history.samples[-1].to_dict() | {"progress": min(1.0, mon.t_h / mon.config.hours)},
            )
        wait = float(job.spec.get("pace_s", 0.0)) - (time.monotonic() - t0)
        if wait > 0:
            time.sleep(wait)
    job.finish(
        "succeeded", f"{mon.config.hours:g} h of production monitored", result=jsonable(summarize(mon))
    )
