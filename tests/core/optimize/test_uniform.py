"""The one-factor derating baseline (``--method uniform``): bisection on the measured constraints."""

import json
import math

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.problems import BangZeroBangTuning, TwoLevelResources
from thermopt_core.optimize.uniform import UniformConfig, UniformDerating, expected_cycle_time_s, factor_point
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def _setup(task, t_max=80.0, seed=1, settings=None):
    thermal = default_thermal_model().with_limits(t_max_c=t_max)
    problem = BangZeroBangTuning(task, default_rx90(), thermal)
    return SimulatedCell(task, thermal_model=thermal, seed=seed, settings=settings), problem


def _rerun(task, problem, command, t_max, cycles=8, seed=77):
    """The answer on a fresh cell with another seed: its measured constraints, events, truths."""
    cell, _ = _setup(task, t_max, seed=seed)
    out = []
    for _ in range(cycles):
        m = cell.execute(command)
        c, _ = problem.measured(m, command)
        out.append((c, m.events, m.truth.stabilised_c))
    return out


@pytest.fixture(scope="module")
def thermal_case():
    return generate_case(1)  # an 11-motion thermally bound task (T_max below the motors' 80 °C)


def test_factor_point_scales_and_caps():
    nominal = np.array([30.0, 40.0, 30.0])
    lo, hi = np.array([5.0, 5.0, 5.0]), np.array([300.0, 100.0, 300.0])
    assert factor_point(nominal, lo, hi, 2.0).tolist() == [60.0, 80.0, 60.0]
    assert factor_point(nominal, lo, hi, 5.0).tolist() == [150.0, 100.0, 150.0]
    assert factor_point(nominal, lo, hi, 0.1).tolist() == [5.0, 5.0, 5.0]


def test_simple_converges_in_a_handful_of_cycles_inside_the_limits():
    task = builtin_task("simple")
    cell, problem = _setup(task)
    opt = UniformDerating(cell, problem)
    res = opt.run()
    assert res.cycles <= 12 and "converged" in res.stop_reason
    assert res.optimized_cycle_time_s < 0.8 * res.nominal_cycle_time_s
    assert res.violations <= 1
    f = opt.best_factor
    assert np.allclose(res.x_best, factor_point(problem.nominal(), *problem.bounds(), f))
    for c, events, truth in _rerun(task, problem, res.command, 80.0):
        assert events == () and np.max(c) <= 0
        assert np.max(truth) <= 80.0 + 0.5


def test_the_answer_is_the_noise_free_boundary_within_the_tolerance():
    """Independent truth: bisection to 1e-5 on a noise-free cell of the same task."""
    task = builtin_task("simple")
    cell, problem = _setup(task)
    opt = UniformDerating(cell, problem)
    opt.run()
    quiet, _ = _setup(task, settings=CellSettings(noise=False, plc_jitter=False))
    allowance = problem.noise_allowance()

    def inside(f):
        cmd = problem.command(factor_point(problem.nominal(), *problem.bounds(), f))
        m = quiet.execute(cmd)
        return not m.events and np.all(problem.measured(m, cmd)[0] + allowance <= 0)

    lo, hi = 1.0, 10.0
    assert inside(lo) and not inside(hi)
    while hi / lo - 1 > 1e-5:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if inside(mid) else (lo, mid)
    # the measured constraint's noise (σ ≈ 1e-3 of the budget) moves the boundary by ~0.3 % in f
    assert opt.best_factor == pytest.approx(lo, rel=0.02)


def test_thermally_bound_generated_task(thermal_case):
    case = thermal_case
    cell, problem = _setup(case.task, case.t_max_c)
    res = UniformDerating(cell, problem).run()
    assert res.cycles < 15 and res.optimized_cycle_time_s < res.nominal_cycle_time_s
    reruns = _rerun(case.task, problem, res.command, case.t_max_c, cycles=6)
    for c, events, _ in reruns:
        assert events == () and np.max(c) <= 0
    # the thermal constraint binds: the hottest point within 1.5 K below T_max (model and truth)
    assert np.max(reruns[-1][2]) == pytest.approx(case.t_max_c, abs=1.5)


def test_an_infeasible_nominal_is_derated_below_one():
    task = builtin_task("simple")  # J1 ~55 °C at the nominal, ~45 °C at half the descriptors
    cell, problem = _setup(task, t_max=52.0)
    opt = UniformDerating(cell, problem)
    res = opt.run()
    assert opt.log[0]["u"] == 0.0 and np.max(opt.log[0]["c"]) > 0
    assert 0.5 < opt.best_factor < 1.0 and res.cycles <= 12
    assert res.optimized_cycle_time_s > res.nominal_cycle_time_s  # slower than the nominal: derated
    # Inside every measured limit on a re-run. (Not asserted: the truth. The shipped identified
    # model reads J1 ~3 K low on this cycle — the identification's error, issue 14 point 2.)
    for c, events, _ in _rerun(task, problem, res.command, 52.0, cycles=4):
        assert events == () and np.max(c) <= 0


def test_an_event_is_never_the_answer_and_tightens_its_motion():
    task = builtin_task("pick_and_place_6kg")  # a 6 kg part declared as 0 kg
    cell, problem = _setup(task)
    opt = UniformDerating(cell, problem)
    opt.run()
    # Feed an event by hand at the answer: it stops being the answer, and its motion tightens.
    best = opt.lo
    label = problem.motions[0].label
    opt.log[best] = {**opt.log[best], "events": [f"{label}: joint_2 torque above its peak (251.0 N·m)"]}
    before = opt.best_factor
    opt._rebracket()
    assert opt.best_factor is None or opt.best_factor < before
    shift = opt._event_shift()
    k = problem.constraint_names.index(f"peak_torque:{label}")
    assert shift[k] > 0 and np.count_nonzero(shift) == 1


def test_resume_is_bit_identical():
    task = builtin_task("pick_and_place_6kg")

    def make():
        return _setup(task, seed=5)

    cell, problem = make()
    straight = UniformDerating(cell, problem)
    full = straight.run()
    cell, problem = make()
    first = UniformDerating(cell, problem)
    for _ in range(3):
        first.step()
    cp = json.loads(json.dumps(first.checkpoint()))
    cell2, problem2 = make()
    resumed = UniformDerating.resume(cell2, problem2, cp)
    res = resumed.run()
    assert [r.to_dict() for r in resumed.reports] == [r.to_dict() for r in straight.reports]
    assert res.to_dict() == full.to_dict()


def test_cancel_stops_and_keeps_the_best():
    cell, problem = _setup(builtin_task("simple"))
    opt = UniformDerating(cell, problem)
    opt.step()
    opt.step()
    opt.cancel()
    assert opt.step() is None and opt.result().stop_reason.startswith("cancelled")
    assert opt.result().cycles == 2


def test_budget_and_bad_inputs():
    cell, problem = _setup(builtin_task("simple"))
    res = UniformDerating(cell, problem, UniformConfig(max_cycles=2)).run()
    assert res.cycles == 2 and "budget" in res.stop_reason
    with pytest.raises(ValueError, match="max_cycles"):
        UniformConfig(max_cycles=1)
    task = builtin_task("simple")
    two_level = TwoLevelResources(task, default_rx90(), default_thermal_model())
    with pytest.raises(ValueError, match="uniform"):
        UniformDerating(SimulatedCell(task), two_level)


def test_expected_cycle_time_counts_waits_at_their_mean():
    task = builtin_task("load_unload")
    cell = SimulatedCell(task, seed=3)
    times = [cell.execute() for _ in range(40)]
    expected = [expected_cycle_time_s(task, m) for m in times]
    # every cycle's expected figure is the same settings' mean (to the tick rounding of the waits)
    assert np.ptp(expected) <= 2 * 0.004 + 1e-9
    assert np.mean([m.cycle_time_s for m in times]) == pytest.approx(np.mean(expected), rel=0.01)


@pytest.mark.parametrize("task_seed", [3, 10])  # torque-bound generated tasks carrying under-declared parts
def test_an_under_declared_payload_leaves_no_torque_event_in_the_answer(task_seed):
    case = generate_case(task_seed)
    assert any(
        g.kind == "gripper" and g.declared_mass_kg is not None and g.declared_mass_kg < g.mass_kg
        for g in case.task.cycle
    )
    cell, problem = _setup(case.task, case.t_max_c, seed=2)
    opt = UniformDerating(cell, problem)
    res = opt.run()
    assert res.cycles <= 12 and opt.best_factor > 1.0
    for c, events, _ in _rerun(case.task, problem, res.command, case.t_max_c, cycles=10, seed=123):
        assert events == () and np.max(c) <= 0
