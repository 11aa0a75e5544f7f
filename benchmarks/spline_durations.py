"""The spline optimum's durations and statuses on seeded generated motions, to compare two commits.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/spline_durations.py OUT.json [--seeds 2026 9090 7] [--n 32]
    PYTHONPATH=$PWD .venv/bin/python benchmarks/spline_durations.py --compare A.json B.json

Each motion of ``random_motions(default_rx90(), n, seed)`` (via share 0.4, 2–4 via points) with its
generated resource is solved at 30 knots (``limit_bound_knots=0``, the optimiser's solve) and at the
defaults; OUT.json maps ``seed-index-{k30,def}`` to [duration s, status]. ``--compare`` prints every
difference (relative duration beyond 1e-12, or a status) and a count: run the first form in a worktree
of each commit (e.g. ``git worktree add /tmp/a <commit>``), then compare. Deterministic (no timing).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def solve_all(seeds: list[int], n: int) -> dict[str, list]:
    from thermopt_core.path.generate import random_motions, thermal_resource
    from thermopt_core.profiles import SplineOptions, spline_optimum
    from thermopt_core.robot import default_rx90
    from thermopt_core.thermal import default_thermal_model

    base, thermal = default_rx90(), default_thermal_model()
    options = {"k30": SplineOptions(knots=30, limit_bound_knots=0), "def": SplineOptions()}
    out: dict[str, list] = {}
    for seed in seeds:
        for i, m in enumerate(random_motions(base, n, seed=seed, via_fraction=0.4, max_via=4)):
            robot = m.robot(base)
            p = thermal_resource(robot, m, thermal)
            for name, opt in options.items():
                r = spline_optimum(robot, m.path, thermal, p, opt)
                out[f"{seed}-{i}-{name}"] = [r.duration, r.status.value]
    return out


def compare(a: dict[str, list], b: dict[str, list]) -> int:
    differ = 0
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            print(f"{key}: only in {'B' if key not in a else 'A'}")
            differ += 1
            continue
        (da, sa), (db, sb) = a[key][:2], b[key][:2]
        if sa != sb or abs(db / da - 1) > 1e-12:
            print(f"{key}: {da:.12g} {sa} -> {db:.12g} {sb} ({db / da - 1:+.2e})")
            differ += 1
    print(f"{len(set(a) | set(b))} solves, {differ} differ (duration beyond 1e-12 relative, or status)")
    return differ


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", nargs="?", help="where to write the durations (JSON)")
    p.add_argument("--seeds", type=int, nargs="+", default=[2026, 9090, 7])
    p.add_argument("--n", type=int, default=32, help="motions per seed (default 32)")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two files written before")
    a = p.parse_args()
    if a.compare:
        sys.exit(1 if compare(*(json.loads(Path(f).read_text()) for f in a.compare)) else 0)
    if not a.out:
        p.error("OUT: where to write the durations (or --compare A B)")
    Path(a.out).write_text(json.dumps(solve_all(a.seeds, a.n)))


if __name__ == "__main__":
    main()
