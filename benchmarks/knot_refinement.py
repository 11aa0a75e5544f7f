"""Issue 15, nested refinement: t_f over every knot count 8…40 on random_motions(rx90, 8, seed=303),
independent solves (spline_optimum per count) against the chain (spline_refinements), in one run.

    PYTHONPATH=$PWD /work/main/.venv/bin/python benchmarks/knot_refinement.py \
        [--lo 8] [--hi 40] [--counts 8,15,30] [--carry]

Prints per motion the increases of t_f of each mode (count → count + 1, relative), the chain's
kept-previous steps, the limit points per piece at the last count, the wall times of both modes
and their ratio, and the chain's t_f relative to the independent one at the same count. The
set-up cache is cleared before each motion's sweep in each mode (every set-up is computed in both).
"""

import argparse
import time

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.profiles.spline_optimum import solve as solve_mod
from thermopt_core.profiles.spline_optimum.refine import spline_refinements
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def increases(tf, counts):
    """(n, n + 1, relative rise) of every rise of t_f from one count to the next."""
    return [
        (counts[i], counts[i + 1], tf[i + 1] / tf[i] - 1) for i in range(len(tf) - 1) if tf[i + 1] > tf[i]
    ]


def t_last(robot, m, th, p, n: int) -> float:
    """Wall time of one independent solve at ``n`` knots (set-up included)."""
    solve_mod._setup_cache.clear()
    t0 = time.perf_counter()
    spline_optimum(robot, m.path, th, p, SplineOptions(knots=n, limit_bound_knots=0))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lo", type=int, default=8)
    ap.add_argument("--hi", type=int, default=40)
    ap.add_argument("--seed", type=int, default=303)
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--counts", type=str, default="", help="comma-separated counts instead of lo…hi")
    ap.add_argument("--carry", action="store_true", help="carry the previous result's check points")
    args = ap.parse_args()
    counts = [int(c) for c in args.counts.split(",")] if args.counts else list(range(args.lo, args.hi + 1))
    rx90, th = default_rx90(), default_thermal_model()
    motions = []
    for m in random_motions(rx90, args.count, seed=args.seed):
        robot = m.robot(rx90)
        motions.append((m, robot, thermal_resource(robot, m, th)))
    wall = {"indep": 0.0, "chain": 0.0}
    rises = {"indep": [], "chain": []}
    last_only = 0.0  # independent solves at the last count alone
    iters = {"indep": 0, "chain": 0}
    kept_total, statuses, worst_rel = 0, {}, 0.0
    for m, robot, p in motions:
        solve_mod._setup_cache.clear()
        t0 = time.perf_counter()
        fixed = [SplineOptions(knots=n, limit_bound_knots=0) for n in counts]
        ind = [spline_optimum(robot, m.path, th, p, o) for o in fixed]
        t_ind = time.perf_counter() - t0
        solve_mod._setup_cache.clear()
        t0 = time.perf_counter()
        ch = spline_refinements(robot, m.path, th, p, counts, carry_points=args.carry)
        t_ch = time.perf_counter() - t0
        last_only += t_last(robot, m, th, p, counts[-1])
        tf_i, tf_c = [r.duration for r in ind], [r.duration for r in ch]
        inc_i, inc_c = increases(tf_i, counts), increases(tf_c, counts)
        kept = [n for n, r in zip(counts, ch, strict=True) if r.info.get("kept_previous")]
        rel = [c / i - 1 for c, i in zip(tf_c, tf_i, strict=True)]
        worst_rel = max(worst_rel, max(rel))
        for r in ch:
            statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
        wall["indep"] += t_ind
        wall["chain"] += t_ch
        rises["indep"] += inc_i
        rises["chain"] += inc_c
        kept_total += len(kept)
        iters["indep"] += sum(r.iterations for r in ind)
        iters["chain"] += sum(r.iterations for r in ch)
        k_i, k_c = ind[-1].info["check_points"].shape[1], ch[-1].info["check_points"].shape[1]
        print(f"{m.label}:")
        print(f"  independent {t_ind:.2f} s, rises {[(a, b, f'{d:+.2e}') for a, b, d in inc_i]}")
        print(f"  chain {t_ch:.2f} s (x{t_ch / t_ind:.2f}), rises {len(inc_c)}, kept previous at {kept}")
        print(f"  chain / independent t_f - 1 per count in [{min(rel):+.2e}, {max(rel):+.2e}]")
        print(f"  limit points per piece at {counts[-1]}: independent {k_i}, chain {k_c}", flush=True)
    big = [d for *_, d in rises["indep"] if d > 1e-9]
    steps = len(motions) * (len(counts) - 1)
    ratio = wall["chain"] / wall["indep"]
    print(f"TOTAL {len(motions)} motions x {len(counts)} counts (carry_points={args.carry}):")
    print(
        f"  rises, independent: {len(rises['indep'])} ({len(big)} above 1e-9, max {max(big, default=0):.2e})"
    )
    print(f"  rises, chain: {len(rises['chain'])}; kept-previous steps {kept_total} of {steps}")
    print(f"  wall: independent {wall['indep']:.1f} s, chain {wall['chain']:.1f} s, ratio {ratio:.3f}")
    print(
        f"  SQP iterations: independent {iters['indep']}, chain {iters['chain']}; chain statuses {statuses}"
    )
    print(f"  largest chain / independent t_f - 1 at one count: {worst_rel:+.2e}")
    print(f"  chain / one independent solve at {counts[-1]} knots alone: {wall['chain'] / last_only:.2f}")


if __name__ == "__main__":
    main()
