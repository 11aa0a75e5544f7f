import numpy as np
import pytest

from thermopt_core.thermal import T_MAX_C, ThermalModel, default_plant, default_thermal_model
from thermopt_core.thermal.defaults import (
    DEFAULT_MODEL_PATH,
    calibration_figures,
    default_identification_report,
    identify_default_model,
)


@pytest.fixture(scope="module")
def figures():
    return calibration_figures(model=default_thermal_model())


def test_shipped_model_loads_with_limit_and_provenance():
    model = default_thermal_model()
    assert isinstance(model, ThermalModel) and model.n_points == 6 and model.n_joints == 6
    np.testing.assert_array_equal(model.t_max_c, T_MAX_C)
    for key in ("robot", "payload", "dataset", "date", "identification"):
        assert key in model.provenance
    assert "Rx90" in model.provenance["robot"] and "seed 2006" in model.provenance["dataset"]
    assert np.all(model.A >= 0) and np.all(model.B >= 0) and np.all(model.gamma > 0)
    assert model.has_uncertainty and np.all(model.quantile_factor(0.95) > 1.6)


def test_a_limit_far_above_the_identification_is_refused_as_extrapolation():
    """The shipped campaign reached 88–90 °C at its hottest points; a limit more than 10 K above
    every temperature it saw would extrapolate eq. 1 (the windings' resistance rise it lacks: a
    review's answer at T_max 150 was 3.65 K over in truth)."""
    model = default_thermal_model()
    hottest = model.identified_max_c
    assert hottest is not None and 85 < hottest.max() < 95 and np.all(hottest > model.t_amb_c + 30)
    assert model.extrapolation() is None  # the shipped 80 °C
    assert model.with_limits(t_max_c=hottest.max() + 9.9).extrapolation() is None
    why = model.with_limits(t_max_c=150.0).extrapolation()
    assert why is not None and "150 °C" in why and "identif" in why
    no_record = ThermalModel(model.A, model.B, model.gamma, model.t_amb_c, 150.0)  # (an older model)
    assert no_record.identified_max_c is None and no_record.extrapolation() is None


def test_above_the_hottest_run_the_bound_carries_the_copper_rise():
    """Above a motor's hottest identification run H_j its Joule heat A_ij·I_j grows by α·(U_j − H_j)
    (and by its own extra heat: / (1 − α·A_jj·I_j)) at every point i it reaches; below every H,
    and at confidence 0, nothing changes."""
    from thermopt_core.thermal.model import COPPER_TEMPERATURE_COEFFICIENT as alpha

    model = default_thermal_model()
    hottest = model.identified_max_c
    v2 = np.full(6, 0.2)
    hot = np.array([12000.0, 0, 0, 0, 0, 0])  # J1 far above its 88 °C
    mild = hot / 10
    plain = model.predict_upper(mild, v2, 0.95, band_only=True)
    assert np.all(plain < hottest) and np.array_equal(model.predict_upper(mild, v2, 0.95), plain)
    plain = model.predict_upper(hot, v2, 0.95, band_only=True)
    assert plain[0] > hottest[0] + 5
    own = model.A[0, 0] * hot[0]  # J1's motor is the only source
    extra = model.A[:, 0] * hot[0] * alpha * (plain[0] - hottest[0]) / (1 - alpha * own)
    expected = plain + extra
    assert extra[0] > 1.0 and 0 < extra[1] < extra[0] and np.all(extra[2:] == 0)
    np.testing.assert_allclose(model.predict_upper(hot, v2, 0.95), expected, rtol=1e-12)
    assert np.array_equal(model.predict_upper(hot, v2, 0.0), model.predict(hot, v2))
    lower, upper = model.predict_band(hot, v2, 0.9)
    assert upper[0] > model._band_within_runs(hot, v2, model.uncertainty.two_sided(0.9), None)[1][0]
    assert lower[0] < model.predict(hot, v2)[0]
    batch = model.predict_upper(np.vstack([mild, hot]), np.vstack([v2, v2]), 0.95)
    np.testing.assert_allclose(batch[1], expected, rtol=1e-12)
    no_record = ThermalModel(
        model.A, model.B, model.gamma, model.t_amb_c, 150.0, uncertainty=model.uncertainty
    )
    np.testing.assert_array_equal(no_record.extrapolation_allowance(hot, plain + 50), np.zeros(6))


def test_calibration_a_holding_6kg_flat_at_rest_stays_10K_below(figures):
    assert figures["a_margin_plant_k"] >= 10 and figures["a_margin_model_k"] >= 10


def test_calibration_b_simple_task_reaches_t_max_near_2_3_s(figures):
    assert 2.1 <= figures["b_t_m_plant_s"] <= 2.5
    assert 2.1 <= figures["b_t_m_model_s"] <= 2.5
    # ... with a sin² peak speed under the J1 limit of 4.12 rad/s.
    assert 2 * 4.52 / figures["b_t_m_plant_s"] < 4.12


def test_calibration_c_slow_simple_task_stays_well_below(figures):
    assert max(figures["c_plant_at_4_s_c"][:2]) <= T_MAX_C - 10
    assert max(figures["c_model_at_4_s_c"][:2]) <= T_MAX_C - 10


def test_calibration_joule_and_friction_both_matter_on_axis_1(figures):
    shares = figures["b_point1_shares_at_2_3_s"]
    assert shares["A11_I1"] >= 0.2 and shares["B11_V1"] >= 0.2
    assert figures["time_constants_h"][0] < 1.5


def test_default_plant_uses_the_simulated_hardware_friction():
    from thermopt_core.robot import simulated_hardware_rx90

    np.testing.assert_allclose(default_plant().params.viscous, simulated_hardware_rx90().viscous)


@pytest.mark.slow
def test_regenerating_the_shipped_model_gives_the_same_numbers():
    shipped = ThermalModel.from_json(DEFAULT_MODEL_PATH.read_text())
    fresh, report = identify_default_model()
    for name in ("A", "B", "gamma", "t_max_c", "t_amb_c"):
        np.testing.assert_allclose(getattr(fresh, name), getattr(shipped, name), rtol=1e-9, atol=1e-15)
    assert fresh.point_names == shipped.point_names
    np.testing.assert_allclose(fresh.identified_max_c, shipped.identified_max_c, rtol=0, atol=0.006)
    assert shipped.has_uncertainty and fresh.has_uncertainty
    np.testing.assert_allclose(fresh.uncertainty.cov, shipped.uncertainty.cov, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(
        fresh.uncertainty.rel_model_error, shipped.uncertainty.rel_model_error, rtol=1e-9
    )
    # The shipped report (what the service shows for the demo model) is this identification's.
    shipped_report = default_identification_report()
    fresh_report = report.to_dict()
    for key in ("A", "B", "gamma"):
        for field in ("value", "stderr", "ci95"):
            np.testing.assert_allclose(
                np.array(fresh_report["parameters"][key][field], dtype=float),
                np.array(shipped_report["parameters"][key][field], dtype=float),
                rtol=1e-9,
                atol=1e-15,
            )
    np.testing.assert_allclose(fresh_report["r2"], shipped_report["r2"], rtol=1e-12)
    np.testing.assert_allclose(
        fresh_report["residuals"]["heldout_error_k"],
        shipped_report["residuals"]["heldout_error_k"],
        atol=1e-9,
    )
