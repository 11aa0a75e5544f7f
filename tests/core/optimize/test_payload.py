"""Parts identified from the controller's torque samples (optimize/payload.py) and their use."""

import json
import re

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, CycleCommand, SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.cell.task import Gripper
from thermopt_core.optimize.payload import ADOPT_MIN_KG, PayloadIdentification
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.robot.hardware import HARDWARE_COULOMB_SCALE, HARDWARE_VISCOUS_SCALE
from thermopt_core.thermal.defaults import default_thermal_model


def _grips(task):
    return {i: s for i, s in enumerate(task.cycle) if isinstance(s, Gripper) and s.action == "grip"}


def _identified(task, thermal, settings=None, seed=0, cycles=1):
    problem = make_problem("bzb", task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=seed, settings=settings)
    ident = PayloadIdentification(task, problem.planner, problem.motions)
    for _ in range(cycles):
        ident.add(cell.execute(), problem.command_profiles(CycleCommand.nominal()))
    return ident


@pytest.mark.parametrize("task_seed", [0, 3, 11, 15])
def test_a_noiseless_cycle_gives_every_part_and_the_friction_error_exactly(task_seed):
    """The regression is exact for the simulated arm (a point part, friction off the catalogue):
    on a noiseless cell one nominal cycle returns each part's true mass and the hardware's
    friction scales (the independent truth: robot/hardware.py) to 1e-6."""
    case = generate_case(task_seed)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    ident = _identified(case.task, thermal, CellSettings(noise=False))
    grips = _grips(case.task)
    assert grips, "the generated task carries parts"
    for part in ident.parts():
        assert part.identified_kg == pytest.approx(grips[part.grip_index].mass_kg, abs=1e-6)
    theta, _ = ident.solve()
    robot, n = default_rx90(), len(ident.grips)
    moved = np.array([np.ptp([m.path.start[j], m.path.end[j]]) > 0 for m in ident.motions for j in range(6)])
    moved = moved.reshape(-1, 6).any(axis=0)
    np.testing.assert_allclose(
        theta[n : n + 6][moved], ((HARDWARE_VISCOUS_SCALE - 1) * robot.viscous)[moved], atol=1e-6
    )
    np.testing.assert_allclose(
        theta[n + 6 :][moved], ((HARDWARE_COULOMB_SCALE - 1) * robot.coulomb)[moved], atol=1e-6
    )


def test_with_sensor_noise_wrong_declarations_are_adopted_and_right_ones_kept():
    """Seeded generated tasks with parts declared wrong (under, over) and right: with the cell's
    sensor noise every identified mass is within 4 standard errors of the truth; a part declared
    right keeps its declaration (not adopted), one declared wrong by more than the resolution is
    adopted."""
    seen = {"wrong": 0, "right": 0}
    for task_seed in (0, 3, 13, 15):
        case = generate_case(task_seed)
        thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
        ident = _identified(case.task, thermal, seed=task_seed)
        grips = _grips(case.task)
        for part in ident.parts():
            true = grips[part.grip_index].mass_kg
            assert part.sigma_kg < 0.05
            assert abs(part.identified_kg - true) <= 4 * part.sigma_kg + 1e-9
            wrong = abs(part.declared_kg - true) > 2 * ADOPT_MIN_KG
            right = part.declared_kg == true
            assert part.adopted == wrong or not (wrong or right)
            seen["wrong"] += wrong
            seen["right"] += right
    assert seen["wrong"] >= 3 and seen["right"] >= 3


def test_an_identified_part_corrects_the_planners_torque_prediction():
    """On a noiseless cell, the nominal cycle's per-motion peak torque predicted with the
    identified part matches the measured one within the friction's share (the declared one
    misses by the part: the palletising-style task declares its 6 kg part as nothing)."""
    task = builtin_task("pick_and_place_6kg")
    thermal = default_thermal_model()
    problem = make_problem("bzb", task, default_rx90(), thermal)
    quiet = CellSettings(noise=False)
    m = SimulatedCell(task, thermal_model=thermal, settings=quiet).execute()
    measured = problem.measured_joint_ratios(m)[: len(problem.motions)]
    declared = problem.predict_command(CycleCommand.nominal()).joint_ratios[: len(problem.motions)]
    ident = PayloadIdentification(task, problem.planner, problem.motions)
    ident.add(m, problem.command_profiles(CycleCommand.nominal()))
    problem.set_part_masses(ident.adopted())
    corrected = problem.predict_command(CycleCommand.nominal()).joint_ratios[: len(problem.motions)]
    err_declared = np.max(np.abs(measured - declared))
    err_corrected = np.max(np.abs(measured - corrected))
    assert err_declared > 0.1  # the part is a tenth of a peak on some joint
    assert err_corrected < 0.25 * err_declared
    assert err_corrected < 0.03  # what is left is the friction (a few % of the peaks)


def test_the_identified_parts_survive_a_checkpoint_and_reach_the_main_stage():
    """A run identifies the parts in its nominal cycles (uniform stage), hands them to the
    method's stage, writes them to its checkpoint, and a resumed run plans with the same masses;
    the result lists every part with its declared and identified mass."""
    task = builtin_task("pick_and_place_6kg")
    thermal = default_thermal_model()
    problem = make_problem("two-level", task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=5)
    opt = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=12))
    for _ in range(8):
        opt.step()
    assert opt.main is not None
    masses = problem.part_masses
    assert masses and masses == opt.uniform_problem.part_masses
    cp = json.loads(json.dumps(opt.checkpoint()))
    fresh = make_problem("two-level", task, default_rx90(), thermal)
    type(opt).resume(SimulatedCell(task, thermal_model=thermal, seed=5), fresh, cp)
    assert fresh.part_masses == masses
    result = opt.result()
    (part,) = result.payloads
    assert part["declared_kg"] == 0.0 and part["adopted"]
    assert part["identified_kg"] == pytest.approx(task.cycle[part["grip_index"]].mass_kg, abs=0.05)


def _with_part(mass_kg: float, declared_kg: float):
    """pick_and_place_6kg with its part's true and declared masses replaced."""
    task = builtin_task("pick_and_place_6kg")
    doc = task.model_dump(mode="json")
    for seg in doc["cycle"]:
        if seg["kind"] == "gripper" and seg["action"] == "grip":
            seg["mass_kg"], seg["declared_mass_kg"] = mass_kg, declared_kg
    doc["name"] = f"part_{mass_kg:g}_declared_{declared_kg:g}"
    return type(task).model_validate(doc)


def test_a_part_declared_far_too_heavy_lets_the_method_start_from_the_identified_one():
    """A 3 kg part declared 19 kg: with the declaration no two-level spline of the carry is
    plannable; the main stage is built with the uniform stage's identified part, so it starts,
    plans the carry for 3 kg (its commands and exported rows say so) and runs without events."""
    from thermopt_core.optimize.export import export_descriptors

    task = _with_part(3.0, 19.0)
    thermal = default_thermal_model()
    problem = make_problem("two-level", task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=2)
    opt = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=14))
    while opt.step() is not None:
        pass
    assert opt.main is not None and opt.refused is None
    (grip,) = problem.part_masses
    assert problem.part_masses[grip] == pytest.approx(3.0, abs=0.05)
    result = opt.result()
    assert result.limit_events == 0
    rows = export_descriptors(problem, result)
    carrying = [k for k, m in enumerate(problem.motions) if m.grip_index == grip]
    for k in carrying:
        assert (
            rows[k]["payload_kg"] == pytest.approx(3.0, abs=0.05) and rows[k]["declared_payload_kg"] == 19.0
        )


def test_a_part_too_heavy_to_hold_ends_the_run_with_a_reason_not_an_exception():
    """A 40 kg part declared as nothing: no motion carrying it stays inside the limits. The
    two-level stage cannot start; the run ends with the uniform stage's result and a stop reason
    naming the motion and the identified mass."""
    task = _with_part(40.0, 0.0)
    thermal = default_thermal_model()
    problem = make_problem("two-level", task, default_rx90(), thermal)
    opt = make_optimisation(
        "two-level",
        SimulatedCell(task, thermal_model=thermal, seed=1),
        problem,
        OptimisationConfig(max_cycles=20),
    )
    while opt.step() is not None:
        pass
    result = opt.result()
    assert opt.main is None and opt.refused is not None
    assert "could not start" in result.stop_reason
    assert re.search(r"carrying (39\.9|40\.0)\d* kg", result.stop_reason)
    assert any(f"{m.label}: " in result.stop_reason for m in problem.motions if m.grip_index is not None)
    (part,) = result.payloads
    assert part["identified_kg"] == pytest.approx(40.0, abs=0.05)
