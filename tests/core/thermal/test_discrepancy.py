"""The band's discrepancy term (thermal/discrepancy.py): a GP of eq. 1's residuals over sqrt(I), sqrt(V),
mean |q̇|; the datasets' mean |q̇| columns; the regime the review found (hot5: eq. 1 under-predicts J1)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell
from thermopt_core.cell.generate import generate_case
from thermopt_core.cell.task import load_task
from thermopt_core.optimize.band_check import band_rows, task_cycles
from thermopt_core.optimize.measured import measured_mean_abs_velocity, measured_mean_squares
from thermopt_core.thermal import ThermalModel, ThermalModelError
from thermopt_core.thermal.dataset import IdentificationError, ThermalDataset
from thermopt_core.thermal.defaults import default_thermal_model
from thermopt_core.thermal.discrepancy import PointDiscrepancy, discrepancy_features
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify
from thermopt_core.thermal.plant import CycleLoad

# A 5 kg part swung on J1 with the arm stretched low, no long pause: mean |q̇_1| high for its mean q̇_1²
# (the review's hot5, written here so the test does not read the benchmark inputs).
HOT5 = {
    "name": "hot5",
    "poses": {
        "low_a": [-1.2, -1.6, -0.5, 0.0, -1.0, 0.0],
        "low_b": [1.2, -1.6, -0.5, 0.0, -1.0, 0.0],
        "mid": [0.0, -1.1, -0.9, 0.0, -1.1, 0.0],
    },
    "start": "low_a",
    "cycle": [
        {"kind": "gripper", "action": "grip", "mass_kg": 5.0, "duration_s": 0.1},
        {
            "kind": "motion",
            "name": "a to b",
            "target": "low_b",
            "path": "via",
            "via": ["mid"],
            "descriptor": {"accel": 35, "vel": 45, "decel": 35},
        },
        {"kind": "gripper", "action": "release", "duration_s": 0.1},
        {"kind": "pause", "duration_s": 0.2},
        {
            "kind": "motion",
            "name": "b to a",
            "target": "low_a",
            "descriptor": {"accel": 35, "vel": 45, "decel": 35},
        },
        {
            "kind": "plc_wait",
            "name": "next",
            "mean_s": 0.3,
            "std_s": 0.1,
            "min_s": 0.1,
            "distribution": "normal",
        },
    ],
}


def _synthetic(seed: int, k: int = 80):
    """Features of one casing pair and residuals that follow W_1 (a known smooth bias) plus noise 0.2 K."""
    rng = np.random.default_rng(seed)
    i2 = rng.uniform(100, 5000, (k, 2))
    v2 = rng.uniform(0.01, 3.0, (k, 2))
    w = np.sqrt(v2) * rng.uniform(0.5, 0.95, (k, 2))
    bias = 3.0 * (w[:, 0] - 0.7)
    return i2, v2, w, bias, bias + rng.normal(0, 0.2, k)


def test_gp_recovers_a_known_bias_and_reverts_to_the_prior_far_away():
    i2, v2, w, _, r = _synthetic(1)
    joints = np.array([0, 1])
    gp = PointDiscrepancy.fit(discrepancy_features(i2, v2, w, joints), r, joints, 0.2)
    ti2, tv2, tw, tbias, _ = _synthetic(2, 40)
    mu, var = gp.predict(discrepancy_features(ti2, tv2, tw, joints))
    assert np.sqrt(np.mean((mu - tbias) ** 2)) < 0.25
    assert np.all(var >= 0) and np.all(np.sqrt(var) < 0.6)
    far_mu, far_var = gp.predict(discrepancy_features(ti2[:1] * 1e4, tv2[:1] * 1e4, tw[:1] * 1e4, joints))
    assert abs(float(far_mu[0])) < 1e-6
    np.testing.assert_allclose(far_var, gp.signal_var + gp.noise_var - 0.2**2, rtol=1e-9)
    again = PointDiscrepancy.from_dict(json.loads(json.dumps(gp.to_dict())))
    np.testing.assert_allclose(again.predict(discrepancy_features(ti2, tv2, tw, joints))[0], mu, rtol=1e-12)


def test_dataset_mean_abs_velocity_round_trips_and_is_validated(tmp_path):
    i2, v2, w, _, _ = _synthetic(3, 12)
    i6, v6, w6 = (np.hstack([a, a, a]) for a in (i2, v2, w))
    t = 40 + np.arange(12)[:, None] + np.zeros((12, 6))
    ds = ThermalDataset(i6, v6, np.full(12, 22.0), t, np.full(12, 21600.0), mean_abs_velocity=w6)
    for suffix in ("csv", "json"):
        back = ThermalDataset.read(ds.write(tmp_path / f"d.{suffix}"))
        np.testing.assert_array_equal(back.mean_abs_velocity, w6)
    assert ds.subset([0, 2]).mean_abs_velocity.shape == (2, 6)
    with pytest.raises(IdentificationError, match="W_2 must be a finite mean"):
        ThermalDataset(
            i6, v6, np.full(12, 22.0), t, np.full(12, 21600.0), mean_abs_velocity=w6 * [1, -1, 1, 1, 1, 1]
        )
    with pytest.raises(IdentificationError, match="mean_abs_velocity is"):
        ThermalDataset(i6, v6, np.full(12, 22.0), t, np.full(12, 21600.0), mean_abs_velocity=w6[:, :3])
    csv_text = ds.to_csv().replace(",W_6", ",X_6")
    with pytest.raises(IdentificationError, match="5 W_j columns for 6 joints"):
        ThermalDataset.from_csv(csv_text)
    doc = ds.to_dict()
    del doc["runs"][3]["W"]
    with pytest.raises(IdentificationError, match="run 4: W missing"):
        ThermalDataset.from_dict(doc)


def test_bound_with_mean_abs_velocity_is_the_gp_one_or_at_least_the_plain_one_and_survives_json():
    # The band alone: these loads reach far above the runs, where the bound adds the copper term.
    model = replace(default_thermal_model(), provenance={})
    u = model.uncertainty
    assert u is not None and u.discrepancy is not None and u.discrepancy_combine == "gp"
    rng = np.random.default_rng(5)
    i2 = rng.uniform(100, 8000, (30, 6))
    v2 = rng.uniform(0.01, 3.0, (30, 6))
    w = np.sqrt(v2) * rng.uniform(0.4, 0.95, (30, 6))
    k = model.quantile_factor(0.95)
    plain = model.predict_upper(i2, v2, 0.95)
    upper = model.predict_upper(i2, v2, 0.95, w)
    np.testing.assert_allclose(upper, model.predict(i2, v2) + u.discrepancy_offset(i2, v2, w, k), rtol=1e-12)
    assert np.any(upper > plain + 0.05) and np.any(upper < plain - 0.05)  # the bias both ways
    np.testing.assert_array_equal(model.predict_upper(i2, v2, 0.0, w), model.predict(i2, v2))
    back = ThermalModel.from_json(model.to_json())
    np.testing.assert_allclose(back.predict_upper(i2, v2, 0.95, w), upper, rtol=1e-12)
    lo, hi = model.predict_band(i2, v2, 0.9, w)
    assert np.all(lo < hi)
    np.testing.assert_allclose(
        hi, model.predict_upper(i2, v2, 0.95, w), rtol=1e-12
    )  # one-sided 95 = 90 % top
    widest = replace(model, uncertainty=replace(u, discrepancy_combine="max"))
    np.testing.assert_allclose(widest.predict_upper(i2, v2, 0.95, w), np.maximum(plain, upper), rtol=1e-12)
    with pytest.raises(ThermalModelError, match="discrepancy_combine"):
        ThermalModel.from_dict(
            json.loads(model.to_json().replace('"discrepancy_combine": "gp"', '"discrepancy_combine": "x"'))
        )


def test_a_model_without_mean_abs_velocity_keeps_its_plain_band():
    res = run_experiments(ExperimentSettings(n_runs=30, seed=3))
    ds = res.dataset
    plain_ds = ThermalDataset(ds.mean_sq_torque, ds.mean_sq_velocity, ds.t_amb_c, ds.t_meas_c, ds.duration_s)
    model = identify(plain_ds, seed=3).model
    assert model.uncertainty.discrepancy is None
    i2, v2, w = ds.mean_sq_torque, ds.mean_sq_velocity, ds.mean_abs_velocity
    np.testing.assert_array_equal(model.predict_upper(i2, v2, 0.95, w), model.predict_upper(i2, v2, 0.95))
    assert identify(ds, seed=3, discrepancy=False).model.uncertainty.discrepancy is None


def test_measured_mean_abs_velocity_matches_the_plant_load():
    from thermopt_core.cell.simulator import CellSettings

    task = load_task(HOT5)
    cell = SimulatedCell(task, seed=2, settings=CellSettings(noise=False, plc_jitter=False))
    m = cell.execute()
    load = CycleLoad.from_traces(m.t, cell._last_true_torque, cell._last_true_velocity)
    waits = [0.3]
    np.testing.assert_allclose(
        measured_mean_abs_velocity(m, waits), load.mean_abs_velocity, rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(measured_mean_squares(m, waits)[1], load.mean_sq_velocity, rtol=1e-9)


def test_hot5_regime_eq1_under_predicts_and_the_bound_now_holds_the_truth():
    """The review's failure: on hot5's cycles near T_max 56 °C the plain 95 % bound lies under the plant's
    true J1 temperature (eq. 1 misses the mean-|q̇| losses there); the bound with the discrepancy holds it."""
    model = default_thermal_model().with_limits(t_max_c=56.0)
    cycles = task_cycles(load_task(HOT5), model, factors=(1.0, 1.3), n_random=0, seed=3)
    rows = band_rows(model, cycles)
    assert len(rows) == 2 and all(r.point == 0 for r in rows)
    assert any(r.true_c > r.upper_plain_c for r in rows)
    assert all(r.true_c <= r.upper_c for r in rows)
    assert all(r.upper_c - r.true_c < 1.5 for r in rows)  # not simply a wide band


@pytest.mark.slow
def test_band_covers_the_truth_on_task_cycles_over_identification_seeds():
    """Monte Carlo: 5 identification seeds × (hot5 + 5 generated tasks), cycles whose estimate is within
    [T_max − 8, T_max + 2] K: the 95 % bound holds the truth in ≥ 95 % of them and never misses by > 0.5 K."""
    tasks = [(load_task(HOT5), 56.0)] + [(c.task, c.t_max_c) for c in map(generate_case, range(5))]
    base = default_thermal_model()
    cycles = [(task_cycles(t, base.with_limits(t_max_c=tm), seed=11), tm) for t, tm in tasks]
    held, excess = [], []
    for seed in (2006, 0, 1, 2, 3):
        model = identify(run_experiments(ExperimentSettings(n_runs=100, seed=seed)).dataset, seed=seed).model
        for cyc, tm in cycles:
            for r in band_rows(model.with_limits(t_max_c=tm), cyc):
                if -8.0 <= r.predicted_c - r.t_max_c <= 2.0:
                    held.append(r.true_c <= r.upper_c)
                    excess.append(r.true_c - r.upper_c)
    assert len(held) >= 100
    assert np.mean(held) >= 0.95, np.mean(held)
    assert max(excess) <= 0.5, max(excess)


def test_the_expected_value_is_the_bands_centre_inside_its_bounds():
    """With the discrepancy term the band is centred on eq. 1 + μ; eq. 1's own point could lie
    outside it (a review's answer: 58.7 °C under [60.8, 61.9], truth 61.4). predict_centre is the
    centre: the mirror point of the one-sided bounds, inside them; eq. 1 without mean |q̇|."""
    model = default_thermal_model()
    rng = np.random.default_rng(11)
    i2 = rng.uniform(100, 3000, (20, 6))
    v2 = rng.uniform(0.01, 2.0, (20, 6))
    w = np.sqrt(v2) * rng.uniform(0.4, 0.95, (20, 6))
    centre = model.predict_centre(i2, v2, w)
    upper = model.predict_upper(i2, v2, 0.95, w, band_only=True)
    lower = model.predict_lower(i2, v2, 0.95, w)
    np.testing.assert_allclose(centre, 0.5 * (lower + upper), rtol=1e-12)
    assert np.all(lower <= centre) and np.all(centre <= upper)
    assert np.max(np.abs(centre - model.predict(i2, v2))) > 0.05  # the bias moves it
    np.testing.assert_array_equal(model.predict_centre(i2, v2, None), model.predict(i2, v2))


def test_a_confidence_of_one_half_bounds_at_the_bands_median_not_at_eq1():
    """Review 18: any confidence ≤ 0.5 gave k = 0 and with it eq. 1's plain point, the bias
    correction dropped: at 0.5 the bound read 67.88 °C under its own centre of 70.24, and the
    truth ended 2.2 K over T_max. 0 stays the report's point estimate; above it the bound is at
    least the band's median (the bias-corrected centre), rising with the confidence."""
    model = default_thermal_model()
    rng = np.random.default_rng(12)
    i2 = rng.uniform(100, 3000, (20, 6))
    v2 = rng.uniform(0.01, 2.0, (20, 6))
    w = np.sqrt(v2) * rng.uniform(0.4, 0.95, (20, 6))
    pred, centre = model.predict(i2, v2), model.predict_centre(i2, v2, w)
    np.testing.assert_array_equal(model.predict_upper(i2, v2, 0.0, w), pred)
    half = model.predict_upper(i2, v2, 0.5, w, band_only=True)
    assert np.all(half >= centre - 1e-12)
    assert np.max(np.abs(half - pred)) > 0.05  # the bias moves it off eq. 1's point
    above = model.predict_upper(i2, v2, 0.51, w, band_only=True)
    assert np.all(above >= half - 1e-12)
    np.testing.assert_allclose(model.predict_lower(i2, v2, 0.5, w), 2 * centre - half, rtol=1e-12)
