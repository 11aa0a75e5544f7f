"""Issue 15, nested refinement: t_f over every knot count 8…40 on random_motions(rx90, 8, seed=303),
independent solves (spline_optimum per count) against the chain (spline_refinements).

    PYTHONPATH=$PWD /work/main/.venv/bin/python review/refine_sweep.py [--lo 8] [--hi 40]

Prints per motion the increases of t_f (count, relative size) of each mode, the kept-previous
steps of the chain, the wall times of both modes and their ratio; the set-up cache is cleared
before each motion's sweep in each mode (every set-up is computed in both).
"""

import argparse
import time

import numpy as np

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.profiles.spline_optimum import solve as solve_mod
from thermopt_core.profiles.spline_optimum.refine import spline_refinements
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def increases(tf, counts):
    return [(counts[i], counts[i + 1], tf[i + 1] / tf[i] - 1) for i in range(len(tf) - 1) if tf[i + 1] > tf[i]]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lo", type=int, default=8)
    ap.add_argument("--hi", type=int, default=40)
    ap.add_argument("--seed", type=int, default=303)
    ap.add_argument("--count", type=int, default=8)
    args = ap.parse_args()
    counts = list(range(args.lo, args.hi + 1))
    rx90, th = default_rx90(), default_thermal_model()
    motions = []
    for m in random_motions(rx90, args.count, seed=args.seed):
        robot = m.robot(rx90)
        motions.append((m, robot, thermal_resource(robot, m, th)))
    tot = {"indep": 0.0, "chain": 0.0}
    n_inc = {"indep": 0, "chain": 0}
    kept_total, it_tot = 0, {"indep": 0, "chain": 0}
    statuses = {}
    for m, robot, p in motions:
        solve_mod._setup_cache.clear()
        t0 = time.perf_counter()
        ind = [spline_optimum(robot, m.path, th, p, SplineOptions(knots=n)) for n in counts]
        t_ind = time.perf_counter() - t0
        solve_mod._setup_cache.clear()
        t0 = time.perf_counter()
        ch = spline_refinements(robot, m.path, th, p, counts)
        t_ch = time.perf_counter() - t0
        tf_i, tf_c = [r.duration for r in ind], [r.duration for r in ch]
        inc_i, inc_c = increases(tf_i, counts), increases(tf_c, counts)
        kept = [n for n, r in zip(counts, ch, strict=True) if r.info.get("kept_previous")]
        gain = max(tf_c[i] / tf_i[i] - 1 for i in range(len(counts)))
        best = min(tf_c[i] / tf_i[i] - 1 for i in range(len(counts)))
        for r in ch:
            statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
        tot["indep"] += t_ind
        tot["chain"] += t_ch
        n_inc["indep"] += len(inc_i)
        n_inc["chain"] += len(inc_c)
        kept_total += len(kept)
        it_tot["indep"] += sum(r.iterations for r in ind)
        it_tot["chain"] += sum(r.iterations for r in ch)
        print(
            f"{m.label}: indep {t_ind:.2f} s, increases {[(a, b, f'{d:+.2e}') for a, b, d in inc_i]}; "
            f"chain {t_ch:.2f} s (x{t_ch / t_ind:.2f}), increases {len(inc_c)}, kept at {kept}; "
            f"chain/indep t_f per count in [{best:+.2e}, {gain:+.2e}]; t_f(40) {tf_i[-1]:.9f} / {tf_c[-1]:.9f}",
            flush=True,
        )
    print(
        f"TOTAL: {len(motions)} motions x {len(counts)} counts; increases indep {n_inc['indep']}, "
        f"chain {n_inc['chain']}; kept-previous steps {kept_total} of {len(motions) * (len(counts) - 1)}; "
        f"wall indep {tot['indep']:.1f} s, chain {tot['chain']:.1f} s, ratio {tot['chain'] / tot['indep']:.3f}; "
        f"SQP iterations indep {it_tot['indep']}, chain {it_tot['chain']}; chain statuses {statuses}"
    )


if __name__ == "__main__":
    main()
