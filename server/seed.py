"""First-start demo data: the Rx90, its thermal model identified on the simulated plant, built-in tasks."""

from __future__ import annotations

import json
from dataclasses import asdict

import sqlite_utils

from thermopt_core.cell import BUILTIN_TASKS, builtin_task
from thermopt_core.robot import DEFAULT_URDF, Rx90Parameters
from thermopt_core.thermal.defaults import default_identification_report, default_thermal_model

from .store import robots, tasks, thermal_models

__all__ = ["queue_demo_job", "seed_demo_data"]

RX90 = "rx90"


def seed_demo_data(db: sqlite_utils.Database) -> bool:
    """Seed an empty store; a store that has a robot is left alone. True if it seeded."""
    if db["robots"].count:
        return False
    params = Rx90Parameters()
    robots.put_robot(
        db,
        RX90,
        "Stäubli Rx90B",
        "6-axis arm, 6 kg nominal payload; kinematics, inertias, friction and limits from the sheet",
        DEFAULT_URDF.read_text(),
        json.loads(json.dumps(asdict(params), default=str)),
    )
    model = default_thermal_model()
    thermal_models.add_thermal_model(db, RX90, RX90, model.to_dict(), default_identification_report())
    for name in BUILTIN_TASKS:
        tasks.create_task(db, builtin_task(name).model_dump(mode="json"), builtin=True)
    return True


def queue_demo_job(db: sqlite_utils.Database) -> int:
    """A short optimisation of the report's simple task, so a first look finds a job to inspect."""
    from .api.routes.jobs import resolve_optimisation
    from .schemas.jobs import OptimisationCreate
    from .store import jobs

    (task_id,) = db.execute("SELECT id FROM tasks WHERE name = 'simple'").fetchone()
    body = OptimisationCreate(
        kind="optimisation",
        task_id=task_id,
        method="bzb",
        max_cycles=60,
        pace_s=0.1,
        label="demo: simple · bzb · 60 cycles",
    )
    spec, label = resolve_optimisation(db, body)
    job_id, _ = jobs.create_job(db, "optimisation", spec, label)
    return job_id
