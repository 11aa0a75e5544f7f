"""SLSQP hand-overs of the spline optimum on seeded random motions (issue 15: none at 30 knots).

Every motion of ``random_motions(rx90, --count, seed)`` for each seed is solved at ``--knots``
with four resources (its own thermal resource ×1, ×0.5, ×0 and ×2; "inactive" motions: no
resource, then the active one ×0.5, ×0, ×2), free and zero end accelerations. Prints the
counts (solves, statuses, SLSQP hand-overs) and every hand-over; ``--out FILE`` writes one row
per solve (label, resource scale, zero end acceleration, status, t_f, hand-overs) as JSON, so
two library versions can be compared solve by solve.

    python benchmarks/spline_fallbacks.py --seeds 15151 31337 4242 --out rows.json
"""

from __future__ import annotations

import argparse
import collections
import json
import time

from thermopt_core.path.generate import GeneratedMotion, random_motions, thermal_resource
from thermopt_core.profiles import InfeasibleBudgetError, SplineOptions, spline_optimum
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

SCALES = (1.0, 0.5, 0.0, 2.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[15151, 31337, 4242])
    p.add_argument("--count", type=int, default=40, help="motions per seed (default 40)")
    p.add_argument("--knots", type=int, default=30)
    p.add_argument("--out", help="write one JSON row per solve here")
    args = p.parse_args(argv)
    base, thermal = default_rx90(), default_thermal_model()
    count: collections.Counter[str] = collections.Counter()
    rows, handovers = [], []
    t0 = time.perf_counter()
    for seed in args.seeds:
        for motion in random_motions(base, args.count, seed):
            robot = motion.robot(base)
            active = GeneratedMotion(motion.label, motion.points, motion.payload_kg, "active")
            own = thermal_resource(robot, active, thermal)
            for scale in SCALES:
                resource = None if motion.thermal == "inactive" and scale == 1.0 else own * scale
                for zea in (False, True):
                    options = SplineOptions(knots=args.knots, zero_end_acceleration=zea, limit_bound_knots=0)
                    try:
                        r = spline_optimum(robot, motion.path, thermal, resource, options)
                    except InfeasibleBudgetError:
                        count["infeasible"] += 1
                        continue
                    count["solves"] += 1
                    count[r.status.value] += 1
                    n = int(r.info["slsqp_fallbacks"])
                    rows.append([motion.label, scale, zea, r.status.value, float(r.profile.duration), n])
                    if n:
                        count["slsqp_handovers"] += 1
                        handovers.append(
                            (seed, motion.label, scale, zea, r.status.value, r.info["solver_message"])
                        )
    print(dict(count), f"{time.perf_counter() - t0:.0f} s wall")
    for h in handovers:
        print(*h)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(rows, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
