"""Durations (repr) and statuses of independent solves: run with PYTHONPATH=/work/main and with the
worktree to confirm spline_optimum is unchanged bit for bit.

    PYTHONPATH=<checkout> /work/main/.venv/bin/python review/indep_fingerprint.py > out.txt
"""

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

rx90, th = default_rx90(), default_thermal_model()
for seed in (303, 2026):
    for m in random_motions(rx90, 8, seed=seed):
        robot = m.robot(rx90)
        p = thermal_resource(robot, m, th)
        for n in (8, 15, 30):
            r = spline_optimum(robot, m.path, th, p, SplineOptions(knots=n))
            print(m.label, n, repr(r.duration), r.status.value, r.iterations, r.evaluations)
