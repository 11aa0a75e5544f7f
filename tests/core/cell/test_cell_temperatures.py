"""The simulated cell's temperature readings, ambient profile and fast-forwarded production."""

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, SimulatedCell, builtin_task
from thermopt_core.cell.ambient import AmbientProfile, AmbientRamp


def test_sensor_and_constant_profile_leave_the_cycles_bit_for_bit():
    task = builtin_task("simple")
    plain = SimulatedCell(task, seed=5)
    sensed = SimulatedCell(
        task, seed=5, settings=CellSettings(temperature_sensor="cycle", ambient=AmbientProfile.constant(25.0))
    )
    for _ in range(2):
        a, b = plain.execute(), sensed.execute()
        assert np.array_equal(a.torque, b.torque) and np.array_equal(a.qd, b.qd)
        assert np.array_equal(a.truth.current_c, b.truth.current_c)
        assert a.temperatures is None and a.ambient_c is None
        assert b.temperatures.values_c.shape == (1, 6) and b.ambient_c == 25.0


def test_per_second_readings_are_timestamped_and_noisy():
    cell = SimulatedCell(builtin_task("simple"), seed=1, settings=CellSettings(temperature_sensor="second"))
    m1, m2 = cell.execute(), cell.execute()
    r = m2.temperatures
    assert r.t_s[0] > m1.temperatures.t_s[-1] and np.all(np.diff(r.t_s) == pytest.approx(1.0))
    resid = r.values_c[-1] - m2.truth.current_c
    assert np.all(np.abs(resid) < 5 * 0.3)


def test_ambient_profile_and_the_plant_following_it():
    prof = AmbientProfile(base_c=20.0, ramps=(AmbientRamp(delta_k=8.0, start_h=1.0, duration_h=4.0),))
    assert prof.at(0.0) == 20.0 and prof.at(3 * 3600.0) == pytest.approx(24.0) and prof.at(9 * 3600.0) == 28.0
    daily = AmbientProfile(base_c=20.0, daily_amplitude_k=3.0, daily_peak_h=15.0)
    assert daily.at(15 * 3600.0) == pytest.approx(23.0) and daily.at(3 * 3600.0) == pytest.approx(17.0)
    with pytest.raises(ValueError, match="duration_h"):
        AmbientRamp(delta_k=1.0, duration_h=0.0)
    # Power off is not modelled; the plant relaxes towards the ambient: hotter workshop, hotter robot.
    cold = SimulatedCell(builtin_task("simple"), seed=0, settings=CellSettings(t_amb_c=20.0))
    warm = SimulatedCell(builtin_task("simple"), seed=0, settings=CellSettings(t_amb_c=20.0, ambient=prof))
    a = cold.fast_forward(6 * 3600.0)
    b = warm.fast_forward(6 * 3600.0)
    assert np.all(b.true_c[-1] - a.true_c[-1] > 6.0)
    assert np.all(b.true_stabilised_c[-1] - a.true_stabilised_c[-1] == pytest.approx(8.0, abs=0.5))


def test_fast_forward_matches_the_plant_exact_steps():
    cell = SimulatedCell(builtin_task("simple"), seed=2)
    span = cell.fast_forward(1800.0)
    m = span.measurement
    plant = cell.plant
    load = plant.load(m.t, cell._last_true_torque, cell._last_true_velocity)
    ref = plant.simulate(load, 25.0, total_s=span.t_s[-1])
    assert np.allclose(span.true_c[-1], ref.representative[-1], atol=1e-6)
    assert cell.clock_s == pytest.approx(span.t_s[-1])
    # The same command again: production goes on without re-running its cycle.
    again = cell.fast_forward(600.0)
    assert again.measurement is m and again.t_s[0] > span.t_s[-1]


def test_fast_forward_repeats_the_expected_cycle_not_the_first_draw():
    """Hours of production average the PLC waits: the plant follows the cycle with every wait at its
    expected duration, whatever the first cycle drew (a review's monitor read 69.9–85.2 °C over five
    seeds of one wide-wait task, three of them false alarms)."""
    task = builtin_task("load_unload")  # two normal PLC waits
    spans = [SimulatedCell(task, seed=s).fast_forward(3600.0) for s in range(4)]
    drawn = {round(sp.measurement.cycle_time_s, 3) for sp in spans}
    assert len(drawn) > 1  # the first cycles differ
    expected = SimulatedCell(task, seed=0).expected_truth().stabilised_c
    for sp in spans:
        assert sp.expected is not None and sp.expected is not sp.measurement
        # (within the cells' own torque noise, which expected_truth leaves out: ~2e-4 K)
        np.testing.assert_allclose(sp.true_stabilised_c[-1], expected, atol=0.01)
        np.testing.assert_allclose(sp.true_c[-1], spans[0].true_c[-1], atol=0.01)
