"""Hard limits as measured constraints: a limit event is a violation, never the answer, not repeated."""

from dataclasses import replace

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.optimize.run import CellOptimisation
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


class _EventAt:
    """A simulated cell whose controller reports a torque event on one motion for chosen commands."""

    def __init__(self, cell: SimulatedCell, label: str, when) -> None:
        self.cell, self.label, self.when = cell, label, when

    @property
    def task(self):
        return self.cell.task

    def execute(self, command=None):
        m = self.cell.execute(command)
        if self.when(command):
            m = replace(m, events=(*m.events, f"{self.label}: joint_2 torque above its peak (251.0 N·m)"))
        return m

    def checkpoint(self):
        return self.cell.checkpoint()

    def restore(self, cp):
        self.cell.restore(cp)


def test_a_limit_event_is_a_violation_and_never_the_answer():
    task = builtin_task("simple")
    thermal = default_thermal_model()
    problem = make_problem("bzb", task, default_rx90(), thermal)
    label = problem.motions[0].label
    fast = {"n": 0}

    def when(command):
        # every command faster than the nominal on the first motion "overloads" it
        if command is None or not command.motions:
            return False
        fast["n"] += 1
        return command.motions[0].descriptor.accel > 31.0

    cell = _EventAt(SimulatedCell(task, thermal_model=thermal, seed=3), label, when)
    opt = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=30))
    res = opt.run()
    flagged = [r for r in opt.reports if r.events]
    assert flagged and all(r.violation for r in flagged)
    assert res.limit_events == len(flagged) and res.violations >= len(flagged)
    assert res.events and label in res.events[0]
    # The answer never carries the event: its first motion stays at or below the event's threshold.
    assert res.command.motions == () or res.command.motions[0].descriptor.accel <= 31.0
    # (How often a synthetic step-shaped limit repeats is not asserted: no model can predict a
    # step; the physical tests below check at most one event per motion.)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["bzb", "two-level"])
def test_an_under_declared_payload_leaves_no_torque_event_in_the_answer(method):
    """pick_and_place_6kg carries 6 kg declared as 0 kg (the issue's 362.5 N·m against 250 N·m)."""
    task = builtin_task("pick_and_place_6kg")
    thermal = default_thermal_model()
    problem = make_problem(method, task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=1)
    res = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=60)).run()
    assert res.optimized_cycle_time_s < 0.6 * res.nominal_cycle_time_s
    # At most one executed cycle with an event per motion, and none in a re-run of the answer.
    assert res.limit_events <= len(problem.motions)
    fresh = SimulatedCell(task, thermal_model=thermal, seed=101, settings=CellSettings())
    assert all(not fresh.execute(res.command).events for _ in range(10))
    assert np.max(np.asarray(res.true_stabilized_temperature_c) - thermal.t_max_c) <= 0


@pytest.mark.slow
def test_generated_under_declared_thermal_task_answers_inside_every_limit():
    case = generate_case(4, max_motions=5)  # three parts, all under-declared; thermally bound
    assert "under" in case.variants["declared"]
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = make_problem("two-level", case.task, default_rx90(), thermal)
    cell = SimulatedCell(case.task, thermal_model=thermal, seed=2)
    res = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=50)).run()
    assert res.optimized_cycle_time_s <= res.uniform_cycle_time_s
    fresh = SimulatedCell(case.task, thermal_model=thermal, seed=202)
    assert all(not fresh.execute(res.command).events for _ in range(8))
    truth = fresh.expected_truth(res.command).stabilised_c
    assert np.max(truth - thermal.t_max_c) <= 0.5


@pytest.mark.slow
def test_a_command_the_controller_cannot_plan_never_runs_and_the_answer_stands():
    """Generated task 11 declares 12.7 kg for an 8.5 kg part: under the learnt margins some
    resources have no spline duration meeting their budget. Such candidates are screened (never
    executed, answered as infeasible) instead of ending the run with an input error."""
    case = generate_case(11)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = make_problem("two-level", case.task, default_rx90(), thermal)
    cell = SimulatedCell(case.task, thermal_model=thermal, seed=1)
    res = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=30)).run()
    assert res.status.value in ("converged", "budget")
    assert res.optimized_cycle_time_s <= res.uniform_cycle_time_s
    assert res.command is not None and not cell.execute(res.command).events


def test_task_settings_over_a_limit_run_once_and_never_again():
    """The task's own descriptors overload the arm (every motion at the hardware maxima with an
    undeclared 6 kg part): one nominal cycle shows it, it is not repeated, refused candidates
    run the slowest settings instead of it, and no motion's event repeats."""
    import json

    from thermopt_core.cell.task import load_task
    from thermopt_core.optimize.problems import BangZeroBangTuning

    d = builtin_task("pick_and_place_6kg").model_dump(mode="json")
    for seg in d["cycle"]:
        if seg["kind"] == "motion":
            seg["descriptor"] = {"accel": 300, "vel": 100, "decel": 300}
    task = load_task(json.dumps(d))
    thermal = default_thermal_model()
    problem = BangZeroBangTuning(task, default_rx90(), thermal)
    opt = CellOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=1), problem, OptimisationConfig(max_cycles=14)
    )
    result = opt.run()
    nominal = [r for r in opt.reports if r.phase == "nominal"]
    assert len(nominal) == 1 and nominal[0].events
    seen: set[str] = set()
    for r in opt.reports:
        labels = {e.split(":", 1)[0] for e in r.events}
        assert not labels & seen, (r.cycle, r.events)
        seen |= labels
    assert opt._fallback != opt.problem.command(opt.nominal_x)
    assert result.x_best and result.limit_events == 1  # (cycles measured over a limit may be more)
