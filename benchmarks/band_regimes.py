"""Issue 14: does the thermal band hold the plant's truth on tasks nobody tuned for?

Seeded Monte Carlo over identification seeds (each a fresh 100-run targeted campaign at T_max 80 °C, the
shipped design) on the cycles of generated tasks (``generate_case(seed)``, each with its own T_max) and of
the review's ``hot5`` (T_max 56 °C): uniform factors and random per-parameter descriptors
(``thermopt_core/optimize/band_check.py``). Kept: cycles whose point estimate at the binding point lies in
[T_max − 8, T_max + 2] K (where an optimiser ends and explores). Printed: coverage of the 95 % bound
without and with the discrepancy term, the mean bound − prediction (the price of the band) and the worst
truth − bound.

usage: PYTHONPATH=$PWD python benchmarks/band_regimes.py [--seeds 2006,0,1,2,3,4,5,7] [--tasks 8]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from thermopt_core.cell import task_from_name_or_file
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.band_check import band_rows, task_cycles
from thermopt_core.thermal.coverage import near_limit_cycles
from thermopt_core.thermal.defaults import default_plant, default_thermal_model
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify

HOT5 = Path(__file__).resolve().parent / "review_inputs" / "hot5.json"
WINDOW_K = (-8.0, 2.0)


def excitation_rows(model, seed: int, n: int = 60) -> dict[str, list]:
    """thermal/coverage.py's near-limit excitation cycles (another seed) against the three bounds."""
    plant = default_plant()
    out: dict[str, list] = {k: [] for k in ("x_plain", "x_new", "x_max", "x_cost_plain", "x_cost_new")}
    out |= {"x_cost_max": [], "x_excess": []}
    loads, ambients, points = near_limit_cycles(model, n, seed + 1000)
    k = model.quantile_factor(0.95)
    for load, t_amb, f in zip(loads, ambients, points, strict=True):
        m = model.with_limits(t_amb_c=t_amb)
        i2, v2, w = load.mean_sq_torque, load.mean_sq_velocity, load.mean_abs_velocity
        pred = m.predict(i2, v2)[f]
        plain = m.predict_upper(i2, v2, 0.95)[f]
        new = m.predict_upper(i2, v2, 0.95, w)[f]
        gp = max(plain, pred + model.uncertainty.discrepancy_offset(i2, v2, w, k)[f])
        true = plant.representative(plant.steady_state(load, float(t_amb)))[f]
        for key, bound in (("plain", plain), ("new", new), ("max", gp)):
            out[f"x_{key}"].append(true <= bound)
            out[f"x_cost_{key}"].append(bound - pred)
        out["x_excess"].append(true - new)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="2006,0,1,2,3,4,5,7")
    ap.add_argument("--tasks", type=int, default=8, help="generated tasks (seeds 0..N-1)")
    ap.add_argument("--confidence", type=float, default=0.95)
    a = ap.parse_args()
    t0 = time.time()
    base = default_thermal_model()
    cases = [("hot5", task_from_name_or_file(str(HOT5)), 56.0)]
    for s in range(a.tasks):
        c = generate_case(s)
        cases.append((f"gen{s}", c.task, c.t_max_c))
    cycles = {name: (task_cycles(task, base.with_limits(t_max_c=t), seed=7), t) for name, task, t in cases}
    print(
        f"cycles: {sum(len(c) for c, _ in cycles.values())} on {len(cases)} tasks ({time.time() - t0:.0f} s)"
    )
    pooled: dict[str, list] = {
        k: [] for k in ("plain", "new", "max", "cost_plain", "cost_new", "cost_max", "excess")
    }
    for seed in [int(s) for s in a.seeds.split(",")]:
        model = identify(run_experiments(ExperimentSettings(n_runs=100, seed=seed)).dataset, seed=seed).model
        per = {"plain": [], "new": [], "max": [], "hot5": []}
        for name, (cyc, t_max) in cycles.items():
            for r in band_rows(model.with_limits(t_max_c=t_max), cyc, a.confidence):
                if not (WINDOW_K[0] <= r.predicted_c - r.t_max_c <= WINDOW_K[1]):
                    continue
                per["plain"].append(r.true_c <= r.upper_plain_c)
                per["new"].append(r.true_c <= r.upper_c)
                pooled["cost_plain"].append(r.upper_plain_c - r.predicted_c)
                pooled["cost_new"].append(r.upper_c - r.predicted_c)
                pooled["excess"].append(r.true_c - r.upper_c)
                if r.upper_max_c is not None:
                    per["max"].append(r.true_c <= r.upper_max_c)
                    pooled["max"].append(r.true_c <= r.upper_max_c)
                    pooled["cost_max"].append(r.upper_max_c - r.predicted_c)
                if name == "hot5":
                    per["hot5"].append(f"{r.true_c - r.upper_plain_c:+.2f}/{r.true_c - r.upper_c:+.2f}")
        exc = excitation_rows(model, seed)
        for key, vals in exc.items():
            pooled.setdefault(key, []).extend(vals)
        pooled["plain"] += per["plain"]
        pooled["new"] += per["new"]
        print(
            f"seed {seed}: {len(per['new'])} task cycles, coverage plain {np.mean(per['plain']):.3f} "
            f"with discrepancy {np.mean(per['new']):.3f} (max form {np.mean(per['max']):.3f}); "
            f"hot5 truth − bound (plain/new): {per['hot5']}"
        )
        print(
            f"  excitation cycles near T_max 80 °C ({len(exc['x_plain'])}): coverage plain "
            f"{np.mean(exc['x_plain']):.3f}, with discrepancy {np.mean(exc['x_new']):.3f} (max form "
            f"{np.mean(exc['x_max']):.3f})"
        )
    print(
        f"pooled {len(pooled['new'])}: coverage plain {np.mean(pooled['plain']):.3f}, with discrepancy "
        f"{np.mean(pooled['new']):.3f}; bound − prediction mean plain {np.mean(pooled['cost_plain']):.2f} K, "
        f"new {np.mean(pooled['cost_new']):.2f} K; worst truth − bound {np.max(pooled['excess']):+.2f} K "
        f"({time.time() - t0:.0f} s)"
    )
    print(
        f"excitation cycles pooled {len(pooled['x_plain'])}: coverage plain "
        f"{np.mean(pooled['x_plain']):.3f}, with discrepancy {np.mean(pooled['x_new']):.3f} "
        f"(bound − prediction {np.mean(pooled['x_cost_new']):.2f}"
        f" K, plain {np.mean(pooled['x_cost_plain']):.2f} K, worst truth − bound "
        f"{np.max(pooled['x_excess']):+.2f} K), max form {np.mean(pooled['x_max']):.3f} "
        f"({np.mean(pooled['x_cost_max']):.2f} K)"
    )
    if pooled["max"]:
        print(
            f"task cycles, the 'max' form: coverage {np.mean(pooled['max']):.3f}, bound − prediction mean "
            f"{np.mean(pooled['cost_max']):.2f} K"
        )


if __name__ == "__main__":
    main()
