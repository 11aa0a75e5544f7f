"""Quick check: re-expression accuracy and one refinement step on gen303-04."""
import numpy as np
from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.profiles.spline_optimum.refine import re_expressed, spline_refined
from thermopt_core.profiles.spline_optimum.knots import knot_placement
from thermopt_core.profiles.spline import SplineTimeLaw
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

rx90 = default_rx90(); th = default_thermal_model()
m = random_motions(rx90, 8, seed=303)[4]
robot = m.robot(rx90); p = thermal_resource(robot, m, th)
print(m.label)
for n, n2 in ((25, 26), (33, 34), (8, 40)):
    a = spline_optimum(robot, m.path, th, p, SplineOptions(knots=n))
    b = spline_optimum(robot, m.path, th, p, SplineOptions(knots=n2))
    knots2 = knot_placement(robot, m.path, n2)[0]
    h2 = re_expressed(a.profile.time_law, knots2)
    law2 = SplineTimeLaw(knots2, h2)
    t = np.linspace(0, a.duration, 20001)
    d = [np.max(np.abs(x - y)) for x, y in zip(a.profile.time_law.evaluate(t), law2.evaluate(t))]
    r = spline_refined(robot, m.path, th, p, SplineOptions(knots=n2), a)
    print(n, n2, f"indep {a.duration:.12f} {b.duration:.12f} rel {(b.duration/a.duration-1):+.2e}",
          f"| reexpr maxdiff lam,ld,ldd {d[0]:.1e} {d[1]:.1e} {d[2]:.1e} dur {law2.duration - a.duration:+.1e}",
          f"| refined {r.duration:.12f} rel {(r.duration/a.duration-1):+.2e} {r.status.value} kept={r.info['kept_previous']} it={r.iterations}")
