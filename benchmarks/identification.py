"""Thermal identification (issue 3): the default 100-run campaign + fit, and 6 h of plant transient.

Target: the default identification (100 trajectories designed, each cycle's torques by inverse dynamics
at 4 ms, 6 h on the plant, noisy sensor, per-point least squares with 5-fold cross-validation) under
30 s; 6 h of robot time on the plant, one exact step per cycle, well under a second.

    .venv/bin/python benchmarks/identification.py
"""

from __future__ import annotations

import time

import numpy as np
from _common import machine, median_time

from thermopt_core.robot import simulated_hardware_rx90
from thermopt_core.thermal.defaults import default_plant, simple_task_cycle
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify


def main() -> None:
    print(f"machine: {machine()}")
    robot = simulated_hardware_rx90()
    plant = default_plant(robot)

    stages: dict[str, list[float]] = {"experiments": [], "fit": []}
    report = None
    for _ in range(3):
        t0 = time.perf_counter()
        result = run_experiments(ExperimentSettings(), plant=plant, robot=robot)
        t1 = time.perf_counter()
        report = identify(result.dataset)
        t2 = time.perf_counter()
        stages["experiments"].append(t1 - t0)
        stages["fit"].append(t2 - t1)
    total = np.median(np.add(stages["experiments"], stages["fit"]))
    experiments, fit = np.median(stages["experiments"]), np.median(stages["fit"])
    assert report is not None
    err = 100 * report.mean_rel_error
    print(f"default identification, 100 runs × 6 h: {total:.2f} s (median of 3;", end=" ")
    print(f"experiments {experiments:.2f} s, fit + 5-fold CV {fit * 1e3:.0f} ms); held-out error {err:.2f} %")

    load = plant.load(*simple_task_cycle(1.75, robot=robot))  # a 4.5 s cycle: 4800 steps in 6 h
    six_h = median_time(lambda: plant.simulate(load, 25.0, total_s=6 * 3600), repeat=10, warmup=1)
    steady = median_time(lambda: plant.steady_state(load, 25.0), repeat=50)
    print(
        f"plant: 6 h transient of a {load.duration:g} s cycle, one exact step per cycle "
        f"({int(np.ceil(6 * 3600 / load.duration))} steps): {six_h * 1e3:.0f} ms (median of 10); "
        f"steady state (fixed point): {steady * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()
