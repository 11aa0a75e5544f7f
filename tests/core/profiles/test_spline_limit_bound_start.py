"""A thermal budget only the limit-bound time law meets: a load held against gravity heats more the
slower the motion, so no stretch of the initial shape meets it, while the fastest spline does."""

import numpy as np
import pytest

from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.profiles import InfeasibleBudgetError, SplineOptions, spline_optimum
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def test_a_budget_only_the_fastest_spline_meets_is_planned_at_the_fastest():
    case = generate_case(13, max_motions=12)  # motion 5 holds its part against gravity on J1
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = TwoLevelResources(case.task, default_rx90(), thermal, table_nodes=3)
    motion = problem.motions[5]
    robot = problem.planner.robot_for(motion)
    opt = SplineOptions(limit_margin=0.144)
    fast = spline_optimum(robot, motion.path, None, None, opt).profile
    b = thermal.budget_rate
    # The fastest spline's own residual (K·s per point), a hair above: the budget it meets.
    resource = fast.heat(thermal, dt=2e-5) - b * fast.duration + 1e-4 * b * fast.duration
    res = spline_optimum(robot, motion.path, thermal, resource, opt)
    assert res.status.value == "optimal"
    assert res.profile.duration == pytest.approx(fast.duration, rel=1e-6)
    heat = res.profile.heat(thermal, dt=2e-5)
    assert np.all(heat - b * res.profile.duration <= resource + 1e-5 * b * res.profile.duration)
    # Well below it, slower does not help (gravity): still refused, with the reason.
    with pytest.raises(InfeasibleBudgetError, match="no duration meets the thermal budget"):
        spline_optimum(robot, motion.path, thermal, resource - 0.2 * b, opt)


def test_a_narrow_interval_of_feasible_stretches_is_found():
    """A budget met only near the stretch of least heat (the closed-form scale search missed it and
    the motion was refused while its own message listed a smallest budget under the allowed)."""
    case = generate_case(13, max_motions=12)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    margins = [0.0335, 0.1244, 0.0534, 0.1245, 0.037, 0.1307, 0.0228, 0.0387]
    problem = TwoLevelResources(case.task, default_rx90(), thermal, limit_margin=margins, table_nodes=3)
    command = problem.motion_command(5, 0.522)
    motion = problem.motions[5]
    robot = problem.planner.robot_for(motion)
    resource = np.asarray(command.resource_ks)
    res = spline_optimum(
        robot, motion.path, thermal, resource, SplineOptions(limit_margin=command.limit_margin)
    )
    assert res.status.value == "optimal" and res.stretch == 1.0
    b = thermal.budget_rate
    heat = res.profile.heat(thermal, dt=2e-5)
    assert np.all(heat - b * res.profile.duration <= resource + 1e-4 * b * res.profile.duration)
