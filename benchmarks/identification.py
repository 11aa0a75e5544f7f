"""Thermal identification (issues 3, 14): the default 100-run campaign + fit, 6 h of plant transient, the
prediction band's cost per call, and (``--seeds``) the band's quality over identification seeds.

Target: the default identification (100 trajectories designed, each cycle's torques by inverse dynamics
at 4 ms, 6 h on the plant, noisy sensor, per-point least squares with 5-fold cross-validation) under
30 s; 6 h of robot time on the plant, one exact step per cycle, well under a second; ``predict_upper``
of one cycle well under a millisecond (it runs per cycle). ``--seeds 7 2006 0 …``: per seed J1's
residual σ (target ≤ 2 K on every seed), its held-out error, the band σ and the 95 % bound's coverage
of the plant's truth on 60 random near-T_max cycles (≈ 15 s a seed).

    .venv/bin/python benchmarks/identification.py [--seeds 7 2006 0 1 2 3 4 5 8 9 10 11] [--design random]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import machine, median_time

from thermopt_core.robot import simulated_hardware_rx90
from thermopt_core.thermal.coverage import check_band
from thermopt_core.thermal.defaults import default_plant, default_thermal_model, simple_task_cycle
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify


def band_cost() -> None:
    """Wall time of the band per call: one cycle (6,) and a batch of 100."""
    model = default_thermal_model()
    rng = np.random.default_rng(0)
    i2, v2 = rng.uniform(1e3, 2e4, (100, 6)), rng.uniform(0.1, 3.0, (100, 6))
    one = median_time(lambda: model.predict_upper(i2[0], v2[0], 0.95), repeat=2000, warmup=50)
    batch = median_time(lambda: model.predict_upper(i2, v2, 0.95), repeat=500, warmup=10)
    print(
        f"predict_upper (point + band at 95 %): one cycle {one * 1e6:.0f} µs, 100 cycles {batch * 1e6:.0f} µs"
    )


def seed_table(seeds: list[int], design: str) -> None:
    """Per identification seed: J1 residual σ, held-out error, band σ near T_max, the 95 % bound's hits."""
    plant = default_plant()
    hits = []
    for s in seeds:
        ds = run_experiments(ExperimentSettings(n_runs=100, seed=s, design=design), plant=plant).dataset
        rep = identify(ds, seed=s, t_max_c=80.0)
        per = np.mean(np.abs(rep.heldout_rel_error), axis=0)
        chk = check_band(rep.model, plant, 0.95, n_cycles=60, seed=10_000 + s)
        hits.append(chk.true_c <= chk.upper_c)
        j1 = chk.point == 0
        band = np.median(chk.std_k[j1]) if j1.any() else float("nan")
        print(
            f"seed {s}: J1 residual σ {rep.sigma_k[0]:.2f} K, J1 held-out mean error {100 * per[0]:.1f} %, "
            f"J1 band σ near T_max {band:.2f} K (median), max residual σ {rep.sigma_k.max():.2f} K, "
            f"95 % bound coverage {chk.coverage:.3f} of {chk.z.size} cycles, z mean {chk.z.mean():+.2f} "
            f"sd {chk.z.std():.2f}",
            flush=True,
        )
    pooled = np.concatenate(hits)
    print(f"pooled coverage of the 95 % bound: {pooled.mean():.3f} ({pooled.size} cycles, {design} design)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="*", default=None, help="also the per-seed band table")
    parser.add_argument("--design", choices=("targeted", "random"), default="targeted")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    band_cost()
    if args.seeds:
        seed_table(args.seeds, args.design)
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
