import numpy as np
import pinocchio as pin
import pytest

from thermopt_core.cell import (
    CellSettings,
    CycleCommand,
    MotionCommand,
    SimulatedCell,
    builtin_task,
    load_task,
)
from thermopt_core.cell.task import Descriptor
from thermopt_core.robot import simulated_hardware_rx90

QUIET = CellSettings(noise=False, plc_jitter=False)


def test_same_seed_same_measurements():
    a = SimulatedCell(builtin_task("load_unload"), seed=11)
    b = SimulatedCell(builtin_task("load_unload"), seed=11)
    c = SimulatedCell(builtin_task("load_unload"), seed=12)
    times_a, times_c = [], []
    for _ in range(3):
        ma, mb, mc = a.execute(), b.execute(), c.execute()
        np.testing.assert_array_equal(ma.torque, mb.torque)
        assert ma.cycle_time_s == mb.cycle_time_s
        np.testing.assert_array_equal(ma.truth.current_c, mb.truth.current_c)
        times_a.append(ma.cycle_time_s)
        times_c.append(mc.cycle_time_s)
    assert not np.array_equal(ma.torque[:100], mc.torque[:100])  # sensor noise
    assert times_a != times_c  # PLC jitter


def test_quiet_torques_equal_the_true_inverse_dynamics():
    task = builtin_task("pick_and_place_6kg")
    cell = SimulatedCell(task, settings=QUIET)
    m = cell.execute()
    true = simulated_hardware_rx90()
    data_by_kg = {}
    # Rebuild q̇, q̈ of each motion from its profile, and Γ per sample with pinocchio.rnea.
    for seg, motion in zip([s for s in m.segments if s.kind == "motion"], cell.motions, strict=True):
        prof = cell.planner.prepare(motion, CycleCommand.nominal().for_task(task)[seg.motion_index])
        i0 = int(round(seg.start_s / 0.004))
        i1 = int(round(seg.end_s / 0.004))
        s = prof.sample(m.t[i0:i1] - seg.start_s)
        from thermopt_core.robot import Payload

        robot = data_by_kg.setdefault(
            motion.true_payload_kg, true.with_payload(Payload.point_mass(motion.true_payload_kg))
        )
        d = robot.model.createData()
        for k in range(0, i1 - i0, 17):
            ref = pin.rnea(robot.model, d, s.q[k], s.qd[k], s.qdd[k])
            ref = ref + robot.viscous * s.qd[k] + robot.coulomb * np.sign(s.qd[k])
            np.testing.assert_allclose(m.torque[i0 + k], ref, rtol=1e-10, atol=1e-9)
            np.testing.assert_allclose(m.qd[i0 + k], s.qd[k], atol=1e-12)


def test_noise_is_there_by_default():
    quiet = SimulatedCell(builtin_task("simple"), settings=QUIET).execute()
    noisy = SimulatedCell(builtin_task("simple"), seed=3).execute()
    diff = noisy.torque - quiet.torque
    sigma = 0.005 * simulated_hardware_rx90().peak_torque
    np.testing.assert_allclose(diff.std(axis=0), sigma, rtol=0.1)


def test_untold_payload_raises_torques_and_true_temperature():
    light = SimulatedCell(builtin_task("pick_and_place"), settings=QUIET).execute()
    heavy = SimulatedCell(builtin_task("pick_and_place_6kg"), settings=QUIET).execute()
    # the planner is not told: the same profiles, so the same timing
    assert heavy.cycle_time_s == light.cycle_time_s
    transfer = [s for s in light.segments if s.label == "transfer"][0]
    sl = slice(int(transfer.start_s / 0.004), int(transfer.end_s / 0.004))
    assert np.mean(heavy.torque[sl, 1] ** 2) > 1.2 * np.mean(light.torque[sl, 1] ** 2)
    assert heavy.truth.stabilised_c[1] > light.truth.stabilised_c[1] + 1.0


def test_pause_of_simple_lowers_the_cycle_average_heat():
    task = builtin_task("simple")
    data = task.model_dump()
    for seg in data["cycle"]:
        if seg["kind"] == "pause":
            seg["duration_s"] = 0.0
    no_pause = load_task(data)
    with_p = SimulatedCell(task, settings=QUIET).execute()
    without = SimulatedCell(no_pause, settings=QUIET).execute()
    assert with_p.cycle_time_s == pytest.approx(without.cycle_time_s + 1.0, abs=1e-9)
    mean_sq = lambda m: np.trapezoid(m.torque[:, 0] ** 2, m.t) / m.cycle_time_s  # noqa: E731
    assert mean_sq(with_p) < mean_sq(without)
    assert with_p.truth.stabilised_c[0] < without.truth.stabilised_c[0]


def test_plant_integrates_across_cycles():
    cell = SimulatedCell(builtin_task("simple"), settings=QUIET)
    temps = [cell.execute().truth.current_c for _ in range(5)]
    assert all(np.all(b > a) for a, b in zip(temps, temps[1:], strict=False))  # heating from ambient
    assert np.all(temps[-1] < cell.execute().truth.stabilised_c)


def test_commands_change_the_motions():
    task = builtin_task("simple")
    fast = CycleCommand.bang_zero_bang([Descriptor(accel=100, vel=100, decel=100)] * 2)
    cell = SimulatedCell(task, settings=QUIET)
    nominal = cell.execute()
    quick = cell.execute(fast)
    assert quick.cycle_time_s < nominal.cycle_time_s - 2.0
    with pytest.raises(ValueError, match="motions"):
        cell.execute(CycleCommand(motions=(MotionCommand(),)))


def test_checkpoint_restore_is_bit_identical():
    a = SimulatedCell(builtin_task("load_unload"), seed=5)
    a.execute()
    cp = a.checkpoint()
    m1 = a.execute()
    b = SimulatedCell(builtin_task("load_unload"), seed=99)
    b.restore(cp)
    m2 = b.execute()
    np.testing.assert_array_equal(m1.torque, m2.torque)
    np.testing.assert_array_equal(m1.truth.current_c, m2.truth.current_c)
    assert m1.cycle_index == m2.cycle_index == 1


@pytest.mark.parametrize(
    "name", ["simple", "pick_and_place", "pick_and_place_6kg", "pick_and_place_9", "load_unload"]
)
def test_identified_model_predicts_each_builtin_task_within_10_percent(name):
    """Issue 5: the identified model on the measured traces against the plant's stabilised truth."""
    from thermopt_core.thermal.defaults import default_thermal_model

    model = default_thermal_model()
    m = SimulatedCell(builtin_task(name), thermal_model=model, seed=2).execute()
    predicted = model.predict_cycle(m.t, m.torque, m.qd)
    truth = m.truth.stabilised_c
    # The temperature within 10 % (measured: at most 5.3 %, simple point 1) ...
    assert np.all(np.abs(predicted - truth) <= 0.10 * truth), (predicted, truth)
    # ... and the stricter rise above ambient within 12 % (measured: at most 10.9 %, simple point 3,
    # a joint holding still; the report's Figure 1 shows the same low-load non-linearity).
    rise_true, rise_pred = truth - model.t_amb_c, predicted - model.t_amb_c
    assert np.all(np.abs(rise_pred - rise_true) <= 0.12 * rise_true), (rise_pred, rise_true)


def test_a_true_part_with_no_steady_state_is_named_by_its_field():
    # 50 kg at 1 m declared as 2 kg (review session 14): the planner holds it, the true wrist does
    # not (75 N·m of gravity on J5, peak 30), and the plant's copper losses run away. The cell
    # names the grip's true mass instead of "no fixed point".

    from thermopt_core.cell import TaskError, load_task
    from thermopt_core.cell.protocol import CycleCommand

    d = {
        "name": "under_declared_50kg",
        "poses": {"low": [-1.9, -1.2, -1.0, 0.0, -0.8, 0.0], "up": [0.0, -0.3, -1.9, 0.0, -0.9, 0.0]},
        "start": "low",
        "cycle": [
            {
                "kind": "gripper",
                "action": "grip",
                "mass_kg": 50.0,
                "declared_mass_kg": 2.0,
                "com_offset_m": 1.0,
            },
            {"kind": "motion", "name": "lift", "target": "up"},
            {"kind": "gripper", "action": "release"},
            {"kind": "motion", "name": "back", "target": "low"},
        ],
    }
    grip = d["cycle"][0]
    task = load_task(d)
    cell = SimulatedCell(task, seed=0)
    with pytest.raises(TaskError) as err:
        cell.execute(CycleCommand.nominal())
    ((field, message),) = err.value.problems
    assert field == f"cycle[{d['cycle'].index(grip)}].mass_kg" and "cannot hold 50 kg" in message


def test_a_plant_without_a_steady_state_names_the_actuator():
    from thermopt_core.thermal import PlantError
    from thermopt_core.thermal.defaults import default_plant

    plant = default_plant(simulated_hardware_rx90())
    t = np.linspace(0.0, 1.0, 251)
    tau = np.zeros((t.size, 6))
    tau[:, 4] = 400.0  # 13× the wrist's peak, held: its copper losses outgrow its cooling
    with pytest.raises(PlantError, match="actuator 5"):
        plant.steady_state(plant.load(t, tau, np.zeros_like(tau)))


def test_holding_a_part_over_a_peak_is_a_limit_event():
    # The part declared 3 kg, 16 kg in truth, held 10 s with the arm out: J2's gravity torque alone is
    # 1.04× its peak while the robot stands still. The controller's events only watched motions.
    from thermopt_core.cell.protocol import CycleCommand

    from ..cell.test_task import _held_only

    doc = _held_only(16.0, declared=3.0)
    doc["cycle"][0]["com_offset_m"] = 0.0
    m = SimulatedCell(load_task(doc), seed=0, settings=QUIET).execute(CycleCommand.nominal())
    held = [e for e in m.events if "holding still" in e]
    assert held and all("joint_2" in e for e in held), m.events
    assert not any(
        "holding still" in e
        for e in SimulatedCell(load_task(_held_only(3.0)), seed=0).execute(CycleCommand.nominal()).events
    )
