import math
from dataclasses import replace

import numpy as np
import pytest

from thermopt_core.robot import simulated_hardware_rx90
from thermopt_core.thermal.defaults import default_plant, simple_task_cycle
from thermopt_core.thermal.plant import CycleLoad, PlantError, PlantParameters, ThermalPlant

FLAGS = ("copper_temperature", "coulomb_loss", "iron_loss", "friction_temperature", "convection_temperature")


@pytest.fixture(scope="module")
def hardware():
    return simulated_hardware_rx90()


@pytest.fixture(scope="module")
def plant(hardware):
    return default_plant(hardware)


@pytest.fixture(scope="module")
def task_load(plant, hardware):
    """The report's simple task at a fast pace (t_m = 2 s): Joule and friction both large."""
    return plant.load(*simple_task_cycle(2.0, robot=hardware))


def _random_load(rng, n=6, duration=3.0):
    return CycleLoad(
        rng.uniform(0, 5000, n) * np.array([1, 1, 0.3, 0.01, 0.01, 0.005]),
        rng.uniform(0, 4, n),
        rng.uniform(0, 1.5, n),
        duration,
    )


def test_losses_match_hand_computation(plant):
    p = plant.params
    t = np.array([0.0, 0.5, 1.0])
    tau = np.zeros((3, 6))
    qd = np.zeros((3, 6))
    tau[:, 0], qd[:, 0] = 50.0, -2.0
    state = np.concatenate([np.full(6, 60.0), np.full(6, 50.0), np.full(6, 40.0)])
    powers = plant.losses(t, tau, qd, state=state, t_amb_c=25.0)

    current = 50.0 / (p.gear_ratio[0] * p.kt[0] * p.efficiency[0])
    joule = 1.5 * p.r_pp20[0] * (1 + 0.00393 * (60.0 - 20.0)) * current**2
    iron = p.iron_loss_w[0] * p.gear_ratio[0] * 2.0 / p.iron_ref_speed
    friction = (p.viscous[0] * 4.0 + p.coulomb[0] * 2.0) * math.exp(-p.friction_temp_coeff * 20.0)
    convection = [p.convection_coeff / r * 15.0**2 for r in p.r_ga]
    assert powers[0] == pytest.approx(joule, rel=1e-12)
    np.testing.assert_allclose(powers[1:6], 0.0, atol=1e-12)
    np.testing.assert_allclose(
        powers[6:12], np.array(p.brake_w) + np.array([iron, 0, 0, 0, 0, 0]), rtol=1e-12
    )
    assert powers[12] == pytest.approx(friction - convection[0], rel=1e-12)
    np.testing.assert_allclose(powers[13:], -np.array(convection[1:]), rtol=1e-12)


def test_linear_plant_losses_are_exactly_the_linear_terms(plant):
    lin = ThermalPlant(plant.params.linear())
    t = np.array([0.0, 1.0])
    tau = np.full((2, 6), 10.0)
    qd = np.full((2, 6), 1.5)
    hot = np.full(18, 90.0)
    p = lin.params
    powers = lin.losses(t, tau, qd, state=hot, t_amb_c=25.0)
    np.testing.assert_allclose(powers[:6], p.copper_coefficient() * 100.0, rtol=1e-12)
    np.testing.assert_allclose(powers[6:12], p.brake_w, rtol=1e-12)
    np.testing.assert_allclose(powers[12:], np.array(p.viscous) * 2.25, rtol=1e-12)


def test_steady_state_equals_end_of_24h_transient(plant, task_load):
    for t_amb in (20.0, 25.0):
        tr = plant.simulate(task_load, t_amb, total_s=24 * 3600)
        ss = plant.representative(plant.steady_state(task_load, t_amb))
        np.testing.assert_allclose(tr.representative[-1], ss, atol=0.01)
        assert tr.t[-1] == pytest.approx(24 * 3600)
        assert np.all(ss > t_amb + 10)


def test_six_hours_is_several_slowest_time_constants(plant):
    # The report measured after 6 h; the rise missing then is e^(−6 h/τ) of the slowest mode.
    tau = plant.time_constants()
    assert 3600 < tau[0] < 6 * 3600 / 4


def test_batch_stepping_agrees_with_per_cycle_stepping(plant, task_load):
    per_cycle = plant.simulate(task_load, 22.0, total_s=6 * 3600).representative[-1]
    batch = plant.representative(plant.simulate_batch([task_load], np.array([22.0]), 6 * 3600, 20.0))[0]
    np.testing.assert_allclose(batch, per_cycle, atol=2e-3)


def test_simulate_runs_a_sequence_of_different_cycles(plant, task_load):
    rest = CycleLoad.rest(np.zeros(6), 30.0)
    tr = plant.simulate([task_load, rest], 25.0, total_s=3600.0)
    # Alternating a hot cycle and a rest: the same as advancing the two by hand.
    state = plant.initial_state(25.0)
    t = 0.0
    k = 0
    while t < 3600.0 - 1e-9:
        cyc = (task_load, rest)[k % 2]
        h = min(cyc.duration, 3600.0 - t)
        state = plant.advance(state, cyc, h, 25.0)
        t += h
        k += 1
    np.testing.assert_allclose(tr.state, state, rtol=1e-12)
    assert np.all(np.diff(tr.t) > 0)


def test_powered_off_arm_cools_to_ambient(plant, task_load):
    hot = plant.steady_state(task_load, 25.0)
    off = CycleLoad.rest(np.zeros(6), 60.0, powered=False)
    cooled = plant.simulate(off, 25.0, total_s=24 * 3600, state0=hot).state
    np.testing.assert_allclose(cooled, 25.0, atol=1e-3)
    # Powered at rest the brakes keep it warm.
    warm = plant.representative(plant.steady_state(CycleLoad.rest(np.zeros(6), 60.0), 25.0))
    assert np.all(warm > 30.0)


def test_linear_plant_is_exactly_eq1_with_its_linear_truth(plant, rng):
    lin = ThermalPlant(plant.params.linear())
    truth = lin.linear_truth()
    at_6h = lin.linear_truth(6 * 3600)
    for _ in range(5):
        load = _random_load(rng)
        t_amb = rng.uniform(20, 25)
        ss = lin.representative(lin.steady_state(load, t_amb))
        expected = t_amb + truth.A @ load.mean_sq_torque + truth.B @ load.mean_sq_velocity + truth.gamma
        np.testing.assert_allclose(ss, expected, rtol=1e-12)
        six = lin.simulate(load, t_amb, total_s=6 * 3600).representative[-1]
        pred6 = t_amb + at_6h.A @ load.mean_sq_torque + at_6h.B @ load.mean_sq_velocity + at_6h.gamma
        np.testing.assert_allclose(six, pred6, rtol=1e-10)
    # The casing structure of report §2.1: point i feels only the joints of its casing.
    mask = np.zeros((6, 6), bool)
    for c in ((0, 1), (2, 3), (4, 5)):
        mask[np.ix_(c, c)] = True
    assert np.all(truth.A[~mask] == 0) and np.all(truth.B[~mask] == 0)
    assert np.all(truth.A[mask] > 0) and np.all(truth.B[mask] > 0) and np.all(truth.gamma > 0)
    assert np.all(at_6h.gamma < truth.gamma)


@pytest.mark.parametrize("flag", FLAGS)
def test_each_non_linearity_changes_the_stabilised_temperature(plant, task_load, flag):
    lin = plant.params.linear()
    on = ThermalPlant(replace(lin, **{flag: True}))
    off = ThermalPlant(lin)
    diff = on.representative(on.steady_state(task_load, 25.0)) - off.representative(
        off.steady_state(task_load)
    )
    assert np.max(np.abs(diff[:2])) > 0.3


def test_copper_resistance_rise_heats_the_winding_measurably(plant, task_load):
    no_rt = ThermalPlant(replace(plant.params, copper_temperature=False))
    with_rt = plant.steady_state(task_load, 25.0)
    without = no_rt.steady_state(task_load, 25.0)
    # 0.39 %/K on a winding some 60 K above 20 °C: the Joule loss rises by about a quarter.
    assert plant.winding(with_rt)[0] - no_rt.winding(without)[0] > 2.0
    assert np.all(plant.representative(with_rt)[:2] > no_rt.representative(without)[:2] + 0.5)


def test_parameters_from_robot_use_its_true_friction(hardware):
    p = PlantParameters.for_robot(hardware)
    np.testing.assert_allclose(p.viscous, hardware.viscous)
    np.testing.assert_allclose(p.coulomb, hardware.coulomb)
    np.testing.assert_allclose(p.gear_ratio, hardware.gear_ratio)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"r_wh": (0.6,) * 5}, "r_wh"),
        ({"c_g": (1.0, 1.0, -1.0, 1.0, 1.0, 1.0)}, "c_g"),
        ({"casings": ((0, 1), (2, 3), (4,))}, "casings"),
        ({"r_casing": (0.5, 1.0)}, "r_casing"),
        ({"friction_temp_coeff": float("nan")}, "friction_temp_coeff"),
        ({"kt": (0.5, 0.8, float("inf"), 0.4, 0.4, 0.4)}, "kt"),
    ],
)
def test_bad_parameters_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(PlantError, match=field):
        PlantParameters(**kwargs)


def test_bad_loads_and_durations_are_refused(plant):
    with pytest.raises(PlantError, match="duration"):
        CycleLoad(np.zeros(6), np.zeros(6), np.zeros(6), -1.0)
    with pytest.raises(PlantError, match="mean_sq_velocity"):
        CycleLoad(np.zeros(6), -np.ones(6), np.zeros(6), 1.0)
    with pytest.raises(PlantError, match="duration"):
        plant.advance(plant.initial_state(25.0), np.zeros(18), 0.0)
    with pytest.raises(PlantError, match="node powers"):
        plant.advance(plant.initial_state(25.0), np.zeros(6), 10.0)


def test_a_long_advance_refreshes_the_temperature_dependent_losses(plant, task_load):
    # One hour in one call: sub-steps of at most 60 s, the same as cycle after cycle.
    one_call = plant.advance(plant.initial_state(25.0), task_load, 3600.0, 25.0)
    cycles = plant.simulate(task_load, 25.0, total_s=3600.0).state
    np.testing.assert_allclose(one_call, cycles, atol=0.02)
    coarse = plant.advance(plant.initial_state(25.0), task_load, 3600.0, 25.0, max_step_s=3600.0)
    assert np.max(np.abs(coarse - cycles)) > 10 * np.max(np.abs(one_call - cycles))
