"""The transient model: time constants recovered within their intervals, warm-ups of left-out runs."""

import numpy as np
import pytest

from thermopt_core.thermal.defaults import default_thermal_model
from thermopt_core.thermal.transient import TransientError, TransientModel, attach_transient, transient_of
from thermopt_core.thermal.transient_defaults import default_transient_model
from thermopt_core.thermal.transient_identification import (
    fit_point_transient,
    identify_transient,
    simulate_traces,
)


def _synthetic(tau, weights, runs, sigma, seed, t_end=6 * 3600.0, dt=60.0):
    """Traces of an exact K-exponential system: rises d_r·(1 − Σ a_rk e^{−t/τ_k}) plus N(0, σ²)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_end + dt / 2, dt)
    d = rng.uniform(10.0, 50.0, runs)
    a = np.clip(np.asarray(weights)[None, :] + rng.normal(0, 0.05, (runs, len(tau))), 0.01, None)
    a /= a.sum(axis=1, keepdims=True)
    shape = 1.0 - (a[:, None, :] * np.exp(-t[None, :, None] / np.asarray(tau)[None, None, :])).sum(axis=2)
    clean = d[:, None] * shape
    return t, clean + rng.normal(0.0, sigma, clean.shape)


def test_time_constants_recovered_within_their_intervals():
    tau = np.array([4000.0, 1100.0])
    t, y = _synthetic(tau, [0.8, 0.2], runs=40, sigma=0.3, seed=5)
    fit = fit_point_transient(t, y, 2)
    assert np.all(fit.tau_ci95_s[:, 0] <= tau) and np.all(tau <= fit.tau_ci95_s[:, 1])
    assert np.all(fit.tau_ci95_s[:, 1] - fit.tau_ci95_s[:, 0] < 0.1 * tau)  # informative, not vacuous
    assert fit.rms_k == pytest.approx(0.3, rel=0.05)


def test_interval_coverage_is_near_95_percent():
    tau = np.array([3600.0, 900.0])
    hits = []
    for seed in range(30):
        t, y = _synthetic(tau, [0.7, 0.3], runs=10, sigma=0.5, seed=100 + seed)
        fit = fit_point_transient(t, y, 2)
        hits.append((fit.tau_ci95_s[:, 0] <= tau) & (tau <= fit.tau_ci95_s[:, 1]))
    coverage = np.mean(hits)
    assert 0.8 <= coverage <= 1.0


def test_one_mode_is_not_enough_for_the_plant(campaign, hardware_robot):
    from thermopt_core.thermal.defaults import default_plant

    traces = simulate_traces(campaign, default_plant(hardware_robot), sample_s=120.0, seed=1)
    one, _ = identify_transient(traces.subset(range(40)), 1)
    two, _ = identify_transient(traces.subset(range(40)), 2)
    # Two modes bring the residual to the sensor's σ (0.3 K); one leaves a systematic shape error.
    assert np.all(two.rms_k < 0.4)
    assert np.max(one.rms_k) > 1.5 * np.max(two.rms_k)


def test_warmup_prediction_on_left_out_runs(campaign, hardware_robot):
    """6 h warm-ups of runs left out of the fit, predicted from cold: ≤ 1 K RMS (over runs, points, time)."""
    from thermopt_core.thermal.defaults import default_plant

    plant = default_plant(hardware_robot)
    traces = simulate_traces(campaign, plant, sample_s=60.0, seed=2)
    fit_runs, left_out = np.arange(70), np.arange(70, 100)
    tm, _ = identify_transient(traces.subset(fit_runs), 2)
    sq = []
    for r in left_out:
        load, t_amb = campaign.loads[r], campaign.trajectories[r].t_amb_c
        stab = plant.representative(plant.steady_state(load, t_amb)) - t_amb
        pred = tm.predict_rise(stab, traces.t_s)
        sq.append((pred - traces.true_rise_k[r]) ** 2)
    rms = float(np.sqrt(np.mean(sq)))
    assert rms <= 1.0


def test_prediction_from_a_measured_state_and_serialisation():
    tm = default_transient_model()
    stab = np.full(6, 40.0)
    t = np.array([0.0, 1800.0, 3600.0, 6 * 3600.0])
    cold = tm.predict_rise(stab, t)
    assert np.allclose(cold[0], 0.0) and np.all(np.diff(cold, axis=0) > 0)
    # Restarting from the state reached after 30 min continues the same curve.
    modes = tm.modes_warming(cold[1], stab)
    resumed = tm.predict_rise(stab, t[1:] - t[1], modes)
    assert np.allclose(resumed, cold[1:], atol=1e-6)
    assert np.all(tm.time_to_within(stab, 1.0) > 3600.0)
    again = TransientModel.from_dict(tm.to_dict())
    assert np.array_equal(again.tau_s, tm.tau_s)
    model = attach_transient(default_thermal_model(), tm)
    assert np.array_equal(transient_of(model).weights, tm.weights)
    with pytest.raises(TransientError, match="weights"):
        TransientModel(tm.tau_s, tm.weights * 2, tm.tau_ci95_s, tm.weight_std, tm.rms_k)
