"""Re-expression accuracy and one refinement step on gen303-04 (random_motions(rx90, 8, seed=303)[4]):

PYTHONPATH=$PWD /work/main/.venv/bin/python review/refine_check.py
"""

import numpy as np

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.profiles.spline import SplineTimeLaw
from thermopt_core.profiles.spline_optimum.knots import knot_placement
from thermopt_core.profiles.spline_optimum.refine import re_expressed, spline_refined
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

rx90 = default_rx90()
th = default_thermal_model()
m = random_motions(rx90, 8, seed=303)[4]
robot = m.robot(rx90)
p = thermal_resource(robot, m, th)
print(m.label)
for n, n2 in ((8, 9), (8, 15), (25, 26), (33, 34), (8, 40)):
    a = spline_optimum(robot, m.path, th, p, SplineOptions(knots=n))
    b = spline_optimum(robot, m.path, th, p, SplineOptions(knots=n2))
    knots2 = knot_placement(robot, m.path, n2)[0]
    law2 = SplineTimeLaw(knots2, re_expressed(a.profile.time_law, knots2))
    t = np.linspace(0, a.duration, 20001)
    d = [np.max(np.abs(x - y)) for x, y in zip(a.profile.time_law.evaluate(t), law2.evaluate(t), strict=True)]
    r = spline_refined(robot, m.path, th, p, SplineOptions(knots=n2), a)
    print(
        f"{n} -> {n2}: independent {a.duration:.12f} -> {b.duration:.12f}"
        f" ({b.duration / a.duration - 1:+.2e}) | re-expressed: max |d lam|, |d lam'|, |d lam''|"
        f" {d[0]:.1e} {d[1]:.1e} {d[2]:.1e}, t_f {law2.duration - a.duration:+.1e}"
        f" | refined {r.duration:.12f} ({r.duration / a.duration - 1:+.2e})"
        f" {r.status.value} kept={r.info['kept_previous']} iterations {r.iterations}"
    )
