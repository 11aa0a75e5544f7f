"""The band a result shows for a measured cycle: its one-sided bounds never cross."""

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.pipeline import make_problem
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


@pytest.mark.parametrize("name", ["pick_and_place", "load_unload", "simple"])
def test_the_lower_bound_is_below_the_upper_one_at_every_point(name):
    """The upper bound carries the discrepancy term's bias (below the point estimate where the
    identification runs show eq. 1 high): the lower bound mirrors it about the band's centre,
    not about the point estimate, so lower ≤ upper everywhere (a review saw J6 at 47.9 [48.2,
    47.6] on pick_and_place). With the confidence at 0 all three are the point estimate."""
    task = builtin_task(name)
    thermal = default_thermal_model()
    problem = make_problem("bzb", task, default_rx90(), thermal, confidence=0.95)
    m = SimulatedCell(task, thermal_model=thermal, seed=1).execute()
    point, lower, upper = problem.measured_band(m)
    assert np.all(lower <= upper + 1e-12)
    assert np.all(upper - lower > 0)
    at0 = make_problem("bzb", task, default_rx90(), thermal, confidence=0.0).measured_band(m)
    np.testing.assert_array_equal(at0[1], at0[0])
    np.testing.assert_array_equal(at0[2], at0[0])
