"""The prediction band of the thermal model: known least-squares answers, JSON, old models, bad input."""

import dataclasses
import json

import numpy as np
import pytest
import scipy.stats

from thermopt_core.thermal import RX90_CASINGS, ThermalModel, ThermalModelError, casing_mask
from thermopt_core.thermal.identification import ThermalDataset, identify, relative_model_error
from thermopt_core.thermal.uncertainty import PredictionUncertainty, UncertaintyError

K_RUNS = 40


def _linear_dataset(
    seed: int, noise_k: float, k: int = K_RUNS, noise_seed: int | None = None
) -> tuple[ThermalDataset, dict]:
    """K runs of an exactly linear 6-point plant (casing pairs), read with Gaussian noise of ``noise_k``
    (drawn from ``noise_seed``, default seed + 1000)."""
    rng = np.random.default_rng(seed)
    mask = casing_mask(6, 6, RX90_CASINGS)
    truth = {
        "A": np.where(mask, rng.uniform(1e-4, 3e-3, (6, 6)), 0.0),
        "B": np.where(mask, rng.uniform(0.5, 5.0, (6, 6)), 0.0),
        "gamma": rng.uniform(10, 20, 6),
    }
    i2 = rng.uniform(500, 2e4, (k, 6))
    v2 = rng.uniform(0.05, 4.0, (k, 6))
    t_amb = rng.uniform(20, 25, k)
    t_true = t_amb[:, None] + i2 @ truth["A"].T + v2 @ truth["B"].T + truth["gamma"]
    ds = ThermalDataset(i2, v2, t_amb, t_true, np.full(k, 21600.0))
    rng_noise = np.random.default_rng(seed + 1000 if noise_seed is None else noise_seed)
    return ds.with_sensor_noise(noise_k, rng_noise), truth


def _design(ds: ThermalDataset, point: int) -> np.ndarray:
    joints = np.flatnonzero(casing_mask(6, 6, RX90_CASINGS)[point])
    return np.column_stack([ds.mean_sq_torque[:, joints], ds.mean_sq_velocity[:, joints], np.ones(ds.n_runs)])


def test_band_matches_the_textbook_ols_prediction_interval():
    """σ of a new observation: σ̂·sqrt(1 + x₀ᵀ(XᵀX)⁻¹x₀) (sensor noise unknown → whole residual counted)."""
    ds, _ = _linear_dataset(seed=5, noise_k=0.4)
    model = identify(ds, sensor_noise_k=0.0, model_error="constant").model
    assert model.has_uncertainty
    # The band alone: the test loads lie above the runs, where the bound adds the copper term.
    model = dataclasses.replace(model, provenance={})
    rng = np.random.default_rng(6)
    i0, v0 = rng.uniform(500, 2e4, (7, 6)), rng.uniform(0.05, 4.0, (7, 6))
    std = model.rise_std(i0, v0)
    assert std.shape == (7, 6)
    for p in range(6):
        x = _design(ds, p)
        theta, rss, *_ = np.linalg.lstsq(x, ds.rise[:, p], rcond=None)
        assert np.all(theta > 0)  # NNLS = OLS here
        s2 = rss[0] / (K_RUNS - 5)
        joints = np.flatnonzero(casing_mask(6, 6, RX90_CASINGS)[p])
        x0 = np.column_stack([i0[:, joints], v0[:, joints], np.ones(7)])
        expected = np.sqrt(s2 * (1 + np.einsum("kp,pq,kq->k", x0, np.linalg.inv(x.T @ x), x0)))
        np.testing.assert_allclose(std[:, p], expected, rtol=1e-8)
    np.testing.assert_allclose(model.quantile_factor(0.95), scipy.stats.t.ppf(0.95, K_RUNS - 5), rtol=1e-12)
    np.testing.assert_array_equal(model.quantile_factor(0.0), np.zeros(6))
    np.testing.assert_array_equal(model.quantile_factor(0.4), np.zeros(6))
    np.testing.assert_allclose(
        model.predict_upper(i0, v0, 0.9), model.predict(i0, v0) + scipy.stats.t.ppf(0.9, 35) * std
    )
    lo, hi = model.predict_band(i0, v0, 0.9)
    half = scipy.stats.t.ppf(0.95, 35) * std
    np.testing.assert_allclose(lo, model.predict(i0, v0) - half)
    np.testing.assert_allclose(hi, model.predict(i0, v0) + half)


def test_known_sensor_noise_leaves_only_the_parameter_term_on_a_linear_plant():
    """On an exactly linear plant the residual is sensor noise: s_i² = max(σ̂² − σ_s², 0) ≈ 0 and the band is
    the confidence interval of the mean, xᵀΣx."""
    ds, _ = _linear_dataset(seed=8, noise_k=0.4)
    model = identify(ds, model_error="constant").model  # σ_s = 0.4 from the dataset's metadata
    assert model.uncertainty.sigma_sensor_k == 0.4
    i0, v0 = ds.mean_sq_torque[:3], ds.mean_sq_velocity[:3]
    cov_term = np.einsum("kp,mpq,kq->km", _full_x(i0, v0), model.uncertainty.cov, _full_x(i0, v0))
    expected = np.sqrt(cov_term + model.uncertainty.sigma_model_k**2)
    np.testing.assert_allclose(model.rise_std(i0, v0), expected, rtol=1e-12)
    relative = identify(ds).model.uncertainty  # s² = b² + ρ²ΔT̂²: here too almost nothing beyond the noise
    assert np.all(relative.model_error_k(np.full(6, 40.0)) < 0.4)
    # σ̂ of 35 dof scatters ±12 % about 0.4 K: what is left is a fraction of the sensor σ.
    assert np.all(model.uncertainty.sigma_model_k < 0.4) and np.mean(model.uncertainty.sigma_model_k) < 0.2


def _full_x(i0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    return np.concatenate([i0, v0, np.ones((i0.shape[0], 1))], axis=1)


def test_confidence_interval_of_the_mean_covers_the_linear_truth_at_the_stated_rate():
    """400 noise draws of a linear plant: the one-sided 90 % bound holds the true rise ≈ 90 % of the time."""
    rng = np.random.default_rng(11)
    i0, v0 = rng.uniform(500, 2e4, (5, 6)), rng.uniform(0.05, 4.0, (5, 6))
    hits = []
    for rep in range(400):
        ds, truth = _linear_dataset(seed=20, noise_k=0.5, noise_seed=5000 + rep)
        model = identify(ds, folds=0, model_error="constant").model
        true_rise = i0 @ truth["A"].T + v0 @ truth["B"].T + truth["gamma"]
        hits.append(true_rise <= model.predict_upper(i0, v0, 0.9) - model.t_amb_c)
    rate = np.mean(hits)
    # Binomial σ of 2000 draws (correlated by point/cycle) at 0.9 is ~0.7 %; the σ_s subtraction clips at 0.
    assert 0.86 <= rate <= 0.95, rate


def test_band_survives_json_with_limits_and_a_model_without_it_still_loads():
    ds, _ = _linear_dataset(seed=5, noise_k=0.4)
    model = identify(ds, t_max_c=120.0).model
    back = ThermalModel.from_json(model.to_json())
    assert back == model and back.has_uncertainty
    np.testing.assert_array_equal(back.uncertainty.cov, model.uncertainty.cov)
    limited = model.with_limits(t_max_c=100.0, t_amb_c=20.0)
    assert limited.has_uncertainty
    i0, v0 = ds.mean_sq_torque[:2], ds.mean_sq_velocity[:2]
    np.testing.assert_array_equal(limited.rise_std(i0, v0), model.rise_std(i0, v0))
    # An old model file (no "uncertainty" key) loads: no band, flagged.
    old = json.loads(model.to_json())
    del old["uncertainty"]
    legacy = ThermalModel.from_dict(old)
    assert not legacy.has_uncertainty
    np.testing.assert_array_equal(legacy.rise_std(i0, v0), np.zeros((2, 6)))
    np.testing.assert_array_equal(legacy.predict_upper(i0, v0, 0.95), legacy.predict(i0, v0))
    lo, hi = legacy.predict_band(i0, v0, 0.95)
    np.testing.assert_array_equal(lo, hi)
    assert legacy.rise_std(i0[0], v0[0]).shape == (6,)


@pytest.mark.parametrize("bad", [1.0, -0.1, float("nan"), "0.9", True, None])
def test_bad_confidence_is_refused_naming_the_field(bad):
    ds, _ = _linear_dataset(seed=5, noise_k=0.4)
    model = identify(ds, t_max_c=120.0).model
    for fn in (
        model.quantile_factor,
        lambda c: model.predict_upper(ds.mean_sq_torque[0], ds.mean_sq_velocity[0], c),
    ):
        with pytest.raises(ThermalModelError, match="confidence"):
            fn(bad)


def test_bad_uncertainty_data_is_refused_naming_the_field():
    good = {"cov": np.zeros((2, 5, 5)).tolist(), "sigma_residual_k": [1.0, 1.0], "dof": [10, 10]}
    PredictionUncertainty.from_dict(good)
    for key, value, msg in [
        ("cov", np.zeros((2, 4, 4)).tolist(), "uncertainty.cov"),
        ("sigma_residual_k", [1.0, -1.0], "sigma_residual_k"),
        ("dof", [0, 10], "uncertainty.dof"),
        ("cov", "x", "uncertainty"),
    ]:
        with pytest.raises(UncertaintyError, match=msg):
            PredictionUncertainty.from_dict(good | {key: value})
    with pytest.raises(UncertaintyError, match="uncertainty.dof: missing"):
        PredictionUncertainty.from_dict({k: v for k, v in good.items() if k != "dof"})


def test_relative_model_error_recovers_a_known_variance_law():
    """Residuals drawn with variance σ_s² + b² + ρ²ΔT̂²: the fit returns b and ρ (20 000 draws)."""
    rng = np.random.default_rng(12)
    fitted = rng.uniform(5.0, 60.0, 20_000)
    sigma_s, b, rho = 0.3, 0.5, 0.03
    resid = rng.normal(0.0, np.sqrt(sigma_s**2 + b**2 + (rho * fitted) ** 2))
    b_hat, rho_hat = relative_model_error(fitted, resid, sigma_s, dof=fitted.size)
    assert b_hat == pytest.approx(b, rel=0.15) and rho_hat == pytest.approx(rho, rel=0.03)
    # Pure sensor noise: nothing left for the model error.
    b0, rho0 = relative_model_error(fitted, rng.normal(0.0, sigma_s, fitted.size), sigma_s, dof=fitted.size)
    assert b0 < 0.05 and rho0 < 1e-3


def test_the_shipped_model_file_from_before_the_band_still_loads():
    """The default model as shipped before issue 14 (``data/rx90_model_before_band.json``, no band)."""
    from pathlib import Path

    text = (Path(__file__).parent / "data" / "rx90_model_before_band.json").read_text()
    old = ThermalModel.from_json(text)
    assert not old.has_uncertainty and "uncertainty" not in old.to_dict()
    i0, v0 = np.full(6, 5e3), np.full(6, 0.5)
    np.testing.assert_array_equal(old.rise_std(i0, v0), np.zeros(6))
    np.testing.assert_array_equal(old.predict_upper(i0, v0, 0.95), old.predict(i0, v0))
    assert ThermalModel.from_json(old.to_json()) == old
