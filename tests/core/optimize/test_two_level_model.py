"""The two-level problem's tabulated model, the modifier's floors, and what the solver is told."""

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.errors import InvalidInput
from thermopt_core.optimize.factor_search import FactorSearch
from thermopt_core.optimize.modifier import ModifierAdaptation
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.optimize.run import CellOptimisation
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


@pytest.fixture(scope="module")
def generated_problem():
    case = generate_case(5, max_motions=4)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    return TwoLevelResources(case.task, default_rx90(), thermal, table_nodes=5)


def test_the_tables_are_the_exact_prediction_at_their_nodes(generated_problem):
    problem = generated_problem
    tables = problem.tables
    nodes = [tables._table(k)[0] for k in range(len(problem.motions))]
    for j in (0, 2, 4):
        x = np.array([ps[j] for ps in nodes])
        exact, tab = problem.predict(x), tables.predict(x)
        assert exact.plannable and tab.plannable
        assert tab.cycle_time_s == pytest.approx(exact.cycle_time_s, rel=1e-12)
        np.testing.assert_allclose(tab.constraints, exact.constraints, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(tab.temperature_c, exact.temperature_c, rtol=1e-10)


def test_between_nodes_the_tables_interpolate_each_motion_alone(generated_problem):
    """Motion k's terms depend on p_k only: moving one resource between two nodes moves the
    cycle time linearly, and the result stays near the exact prediction."""
    problem = generated_problem
    tables = problem.tables
    ps = tables._table(0)[0]
    base = np.array([tables._table(k)[0][2] for k in range(len(problem.motions))])
    times = []
    for w in (0.0, 0.25, 0.5, 1.0):
        x = base.copy()
        x[0] = (1 - w) * ps[1] + w * ps[2]
        times.append(tables.predict(x).cycle_time_s)
    assert times[1] - times[0] == pytest.approx(0.25 * (times[3] - times[0]), rel=1e-9, abs=1e-12)


def test_the_default_tables_are_near_the_exact_model_between_nodes():
    """With the default 17 nodes, midway between any two nodes of a motion the cycle time and
    the limits are within a small fraction of the exact prediction (the start's search model;
    the screen and the cycles use the exact one)."""
    case = generate_case(5, max_motions=4)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = TwoLevelResources(case.task, default_rx90(), thermal)
    tables = problem.tables
    base = np.array([tables._table(k)[0][8] for k in range(len(problem.motions))])
    ps = tables._table(1)[0]
    for j in range(0, len(ps) - 1, 3):
        x = base.copy()
        x[1] = 0.5 * (ps[j] + ps[j + 1])
        tab, exact = tables.predict(x), problem.predict(x)
        assert tab.cycle_time_s == pytest.approx(exact.cycle_time_s, rel=5e-3)
        th = problem.thermal_slice
        np.testing.assert_allclose(tab.constraints[th], exact.constraints[th], atol=2e-3)
        # A peak can move to another joint, or the time law between limit-bound and thermally
        # bound, between nodes: the tables are then optimistic by at most a few % of a limit
        # (they can be more cautious than that; the screen uses the exact model anyway).
        assert np.all(tab.constraints[th.stop :] >= exact.constraints[th.stop :] - 0.05)


def test_a_new_margin_rebuilds_only_that_motions_table(generated_problem):
    problem = generated_problem
    tables = problem.tables
    before = [tables._table(k) for k in range(len(problem.motions))]
    old = problem.limit_margins
    try:
        margins = old.copy()
        margins[1] = 0.2
        problem.set_limit_margins(margins)
        after = [tables._table(k) for k in range(len(problem.motions))]
        assert after[1][1] is not before[1][1]
        assert all(after[k][1] is before[k][1] for k in range(len(after)) if k != 1)
        # A tighter margin never lets the fastest spline peak higher.
        assert after[1][1][-1].limits[0] <= before[1][1][-1].limits[0] + 1e-9
    finally:
        problem.set_limit_margins(old)


def test_margins_are_checked(generated_problem):
    with pytest.raises(InvalidInput, match="limit_margin"):
        generated_problem.set_limit_margins(0.9)
    with pytest.raises(InvalidInput, match="table_nodes"):
        TwoLevelResources(generated_problem.task, default_rx90(), generated_problem.thermal, table_nodes=1)


def test_a_passed_limit_is_a_floor_the_anchor_keeps():
    """After a cycle over a limit the factor there never falls back below what it showed, even
    when the modifier is re-anchored at a point whose own factor is lower."""
    ratio = np.array([False, True])
    mod = ModifierAdaptation(2, ratio)
    mod.anchor(1.0, np.array([-0.2, -0.5]), 1.0, np.array([-0.1, -0.45]))  # k = 0.55 / 0.5 = 1.1
    assert mod.scale[1] == pytest.approx(1.1)
    mod.raise_to(1, -0.4, 0.2)  # measured 1.2 where 0.6 was predicted: k = 2
    assert mod.floor[1] == pytest.approx(2.0) and mod.scale[1] == pytest.approx(2.0)
    mod.anchor(1.0, np.array([-0.2, -0.5]), 1.0, np.array([-0.1, -0.45]))
    assert mod.scale[1] == pytest.approx(2.0)  # the floor stands
    assert mod.bias_c[0] == pytest.approx(0.1)  # thermal: the anchor's offset
    mod.update(1.0, np.array([-0.2, -0.5]), 1.0, np.array([-0.1, -0.45]))
    assert mod.scale[1] >= 2.0 - 1e-12
    fresh = ModifierAdaptation(2, ratio)
    fresh.restore(mod.state())
    np.testing.assert_array_equal(fresh.floor, mod.floor)
    legacy = {k: v for k, v in mod.state().items() if k != "floor"}  # an older checkpoint
    fresh.restore(legacy)
    np.testing.assert_array_equal(fresh.floor, np.ones(2))


def test_the_factor_bracket_follows_the_kept_factor_down():
    search = FactorSearch(-1.0, 1.0, 0.3, lambda u: u - 0.5)
    search.hi = 0.35
    search.sync(0.1)  # repeats demoted the point at 0.3: the bracket re-opens below it
    assert search.lo == 0.1 and search.hi == 0.35
    search.sync(0.2)  # a higher kept factor is the solver's own business (told feasible)
    assert search.lo == 0.1
    search.sync(None)
    assert search.lo is None and search.hi == 0.35


def test_a_screened_upper_end_is_judged_again_once_the_model_learns_more():
    """A factor the screen refused (never run) is the bracket's upper end only while the model
    still refuses it: re-anchored nearer (the boundary moved from ln f 0.5 to 1.0), the search
    goes past it; a factor measured over a limit stays the upper end whatever the model says."""
    boundary = {"u": 0.5}
    search = FactorSearch(-1.0, 2.0, 0.0, lambda u: u - boundary["u"])
    u = float(search.ask()[0])
    assert abs(u - 0.5) < 1e-4  # the model's boundary
    search.tell(10.0, np.ones(1), feasible=False, screened=True)
    assert search.hi == u and search.hi_screened
    boundary["u"] = 1.0  # the modifier, anchored at a kept point nearer, moves the boundary up
    assert abs(float(search.ask()[0]) - 1.0) < 1e-4 and search.hi is None
    search.tell(10.0, np.ones(1), feasible=False)  # run, and measured over a limit
    assert abs(search.hi - 1.0) < 1e-4 and not search.hi_screened
    boundary["u"] = 1.5  # the model now says inside there: the measurement stands
    assert 0.0 < float(search.ask()[0]) < search.hi and abs(search.hi - 1.0) < 1e-4
    restored = FactorSearch(-1.0, 2.0, 0.0, lambda u: u - boundary["u"], state=search.state())
    assert restored.hi == search.hi and not restored.hi_screened


def test_the_solver_is_told_each_constraint_with_its_allowance():
    """What the solver hears for a cycle it ran is the measurement plus the noise allowance
    (how the screen and the kept test judge it); for a screened one, the corrected model plus it."""
    task = builtin_task("simple")
    robot = default_rx90()
    thermal = default_thermal_model()
    from thermopt_core.optimize.problems import BangZeroBangTuning

    problem = BangZeroBangTuning(task, robot, thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=4)
    opt = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=24))
    opt.run()
    solver = [r for r in opt.reports if r.phase == "solver" and not r.screened and not r.events]
    assert solver
    for r in solver:
        np.testing.assert_allclose(
            r.answer_constraints, np.add(r.constraints, r.noise_allowance), rtol=0, atol=1e-12
        )


def test_large_margins_move_the_lower_bound_to_a_plannable_resource():
    """A margin that leaves the splines little torque can make the nominal's heat unreachable:
    the lower bound is then the lowest resource the spline can meet, never an unplannable one."""
    case = generate_case(3, max_motions=12)  # its 7th motion cannot meet its nominal's heat at 0.05
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    loose = TwoLevelResources(case.task, default_rx90(), thermal)
    tight = TwoLevelResources(case.task, default_rx90(), thermal, limit_margin=0.05)
    lo_loose, hi_loose = loose.bounds()
    lo, hi = tight.bounds()
    assert tight.predict(lo).plannable and tight.predict(tight.nominal()).plannable
    # (each lower bound is a bisection to 1/4096 of its own range)
    resolution = np.maximum(hi, hi_loose) / 4096
    assert np.all(lo >= lo_loose - resolution) and np.all(lo < hi)
    assert loose.predict(lo_loose).plannable


def test_resources_are_counted_over_each_motions_nominal_at_every_point():
    """p = 0 gives each motion its own bang-zero-bang residual at every point: its spline is no
    hotter than the nominal motion at any point (independently: the profile's own heat), and the
    cycle at the lower bounds is no hotter than the task's nominal cycle at any point. (Absolute
    seconds at every point gave each motion every point's budget: generated_13 bound at J5.)"""
    from thermopt_core.cell import CycleCommand

    case = generate_case(13, max_motions=12)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = TwoLevelResources(case.task, default_rx90(), thermal, table_nodes=3)
    # Its third part is over-declared: with the declared mass its nominal is predicted 7.6 K over
    # T_max (and the range would reach below 0); the run plans with the masses the cell showed.
    problem.set_part_masses(
        {m.grip_index: m.true_payload_kg for m in case.task.resolve() if m.grip_index is not None}
    )
    lo, hi = problem.bounds()
    b = thermal.budget_rate
    for k, motion in enumerate(problem.motions):
        profile = problem.planner.prepare(motion, problem.motion_command(k, float(lo[k])))
        residual = (profile.heat(thermal, dt=2e-5) - b * profile.duration) / b
        allowed = problem.nominal_residuals[k] + lo[k]
        assert np.all(residual <= allowed + 1e-4)
        assert lo[k] >= 0.0 and hi[k] > lo[k]
    nominal = problem.predict_command(CycleCommand.nominal())
    low = problem.predict(lo)
    assert low.plannable

    # The cycle's residual at every point (s of budget, point estimate) moves by Σ p_i at most
    # (the controller's 4 ms samples of the bang-zero-bang switches: a few 0.01 s).
    def residual_s(pred):
        return (pred.temperature_c - thermal.t_max_c) / thermal.budget_rate * pred.cycle_time_s

    assert np.all(residual_s(low) <= residual_s(nominal) + np.sum(lo) + 0.05)
    assert low.cycle_time_s < nominal.cycle_time_s


def test_a_nominal_over_t_max_extends_the_range_below_the_nominals_heat():
    """Where the cycle of every motion as hot as its nominal (p = 0) is over T_max — by the model,
    or by what the cell measured over it (:meth:`set_thermal_offset`) — the lower bounds go below
    0 and the safe point is inside; a cycle inside at p = 0 keeps the range from 0. (A review's
    two-level stage on a nominal 1 % over T_max was refused on every candidate.)"""
    thermal = default_thermal_model().with_limits(t_max_c=60.0)
    problem = TwoLevelResources(builtin_task("load_unload"), default_rx90(), thermal, table_nodes=3)
    lo, _ = problem.bounds()
    m = thermal.n_points
    c0 = problem.predict(lo).constraints[:m]
    assert np.all(lo >= 0.0) and np.max(c0) <= 0.0  # inside at p = 0: the range is unchanged
    # The cell measured that cycle hotter than the model at its worst point: over T_max by 0.02.
    offset = np.zeros(m)
    worst = int(np.argmax(c0))
    offset[worst] = -c0[worst] + 0.02
    problem.set_thermal_offset(offset)
    low, high = problem.bounds()
    assert np.all(low < 0.0) and np.all(high > low)
    pred = problem.predict(low)
    assert pred.plannable and np.max(pred.constraints[:m] + offset) < 0.0  # the safe point is inside
    # A cycle measured inside (the uniform stage's answer: here every descriptor × 0.6) bounds the
    # reach: COOLING_REACH (3) times what its motions cooled at the cooled points, never more than 2E.
    from thermopt_core.cell import CycleCommand
    from thermopt_core.cell.task import Descriptor

    slowed = CycleCommand.bang_zero_bang(
        [
            Descriptor(
                accel=0.6 * m.motion.descriptor.accel,
                vel=0.6 * m.motion.descriptor.vel,
                decel=0.6 * m.motion.descriptor.decel,
            )
            for m in problem.motions
        ]
    )
    problem.set_cooling_reference(slowed)
    near, _ = problem.bounds()
    assert np.all(near >= low - 1e-9) and np.all(near < 0.0) and np.any(near > low + 1e-3)
    problem.set_cooling_reference(None)
    problem.set_thermal_offset(np.zeros(m))
    assert np.array_equal(problem.bounds()[0], lo)
    with pytest.raises(InvalidInput, match="thermal_offset"):
        problem.set_thermal_offset([np.nan] * m)
