import json
import math

import numpy as np
import pytest

from thermopt_core.thermal.identification import IdentificationError, ThermalDataset, fit_point, identify


def _dataset(k=8, n=6, seed=0, **overrides):
    rng = np.random.default_rng(seed)
    args = {
        "mean_sq_torque": rng.uniform(10, 1000, (k, n)),
        "mean_sq_velocity": rng.uniform(0.1, 5, (k, n)),
        "t_amb_c": rng.uniform(20, 25, k),
        "t_meas_c": rng.uniform(40, 70, (k, n)),
        "duration_s": np.full(k, 21600.0),
    }
    return ThermalDataset(**(args | overrides))


def test_linear_plant_is_recovered_to_1e_6_without_noise(linear_campaign, linear_plant):
    report = identify(linear_campaign.dataset, t_max_c=300.0)
    truth = linear_plant.linear_truth(horizon_s=linear_campaign.settings.duration_s)
    for est, true in ((report.A, truth.A), (report.B, truth.B), (report.gamma, truth.gamma)):
        m = est.estimated
        np.testing.assert_allclose(est.value[m], true[m], rtol=1e-6)
        assert np.all(est.value[~m] == 0) and np.all(est.stderr[~m] == 0) and not est.at_bound[m].any()
    assert report.A.estimated.sum() == 12 and report.gamma.estimated.all()
    assert report.mean_rel_error < 1e-8
    np.testing.assert_allclose(report.r2, 1.0, atol=1e-12)


def test_95_percent_intervals_cover_the_truth_in_90_to_99_percent_of_200_repetitions(
    linear_campaign, linear_plant
):
    # The design and the plant's noiseless temperatures are fixed; only the sensor noise is drawn again.
    clean = linear_campaign.dataset
    truth = linear_plant.linear_truth(horizon_s=linear_campaign.settings.duration_s)
    hits = []
    for rep in range(200):
        noisy = clean.with_sensor_noise(0.3, np.random.default_rng([7, rep]))
        # (the parameters' intervals are the subject: no discrepancy GP, 200 times)
        r = identify(noisy, folds=0, t_max_c=300.0, discrepancy=False)
        hits.append(
            np.concatenate(
                [
                    r.A.covers(truth.A)[r.A.estimated],
                    r.B.covers(truth.B)[r.B.estimated],
                    r.gamma.covers(truth.gamma),
                ]
            )
        )
    coverage = np.mean(hits, axis=0)  # per parameter, over the repetitions
    assert coverage.size == 30
    assert np.all((coverage >= 0.90) & (coverage <= 0.99)), coverage
    assert 0.93 <= coverage.mean() <= 0.97


def test_non_linear_plant_gives_2_to_10_percent_held_out_error(campaign):
    report = identify(campaign.dataset, t_max_c=300.0)
    assert 0.02 <= report.mean_rel_error <= 0.10
    assert report.max_rel_error > report.mean_rel_error
    assert report.heldout_rel_error.shape == (100, 6)
    assert "5-fold" in report.heldout_method
    assert np.all(report.r2 > 0.9) and np.all(report.r2 < 0.9999)


def test_report_is_json_serialisable_with_the_documented_fields(campaign):
    d = identify(campaign.dataset, t_max_c=300.0).to_dict()
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    for key in ("A", "B", "gamma"):
        p = back["parameters"][key]
        lo, hi = np.array(p["ci95"][0]), np.array(p["ci95"][1])
        assert np.all(lo <= np.array(p["value"])) and np.all(np.array(p["value"]) <= hi)
        assert {"value", "stderr", "ci95", "estimated", "at_bound", "unit"} <= set(p)
    assert back["runs"] == 100 and len(back["r2"]) == 6
    assert 0 < back["mean_rel_error"] < back["max_rel_error"]
    assert len(back["residuals"]["I"]) == 100 and len(back["residuals"]["heldout_rel_error"][0]) == 6
    assert back["model"]["schema"] == "thermopt.thermal_model/1"


def test_csv_and_json_round_trip_exactly(campaign, tmp_path):
    ds = campaign.dataset
    for name in ("runs.csv", "runs.json"):
        back = ThermalDataset.read(ds.write(tmp_path / name))
        for field in ("mean_sq_torque", "mean_sq_velocity", "t_amb_c", "t_meas_c", "duration_s", "run"):
            np.testing.assert_array_equal(getattr(back, field), getattr(ds, field))
        assert back.point_names == ds.point_names
    a = identify(ds, t_max_c=300.0)
    b = identify(ThermalDataset.read(tmp_path / "runs.csv"), t_max_c=300.0)
    np.testing.assert_array_equal(a.A.value, b.A.value)


def test_fewer_runs_than_parameters_is_refused():
    with pytest.raises(
        IdentificationError, match="need at least 5 runs to fit 5 parameters per point, got 3"
    ):
        identify(_dataset(k=3))


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            {"duration_s": np.array([21600.0, 21600, -5, 21600, 21600, 21600, 21600, 21600])},
            "run 3: duration must be > 0",
        ),
        ({"mean_sq_velocity": np.ones((8, 5))}, "shapes: mean_sq_velocity"),
        ({"t_meas_c": np.ones((7, 6))}, "shapes: t_meas_c"),
        ({"t_amb_c": np.ones(9)}, "shapes: t_amb_c"),
        ({"run": np.array([1, 2, 3, 4, 5, 6, 7, 7])}, "run 7 appears twice"),
    ],
)
def test_bad_data_is_refused_naming_the_problem(overrides, message):
    with pytest.raises(IdentificationError, match=message):
        _dataset(**overrides)


def test_nan_and_negative_entries_name_run_and_column():
    i2 = np.ones((8, 6))
    i2[6, 1] = np.nan
    with pytest.raises(IdentificationError, match="run 7: I_2 is NaN"):
        _dataset(mean_sq_torque=i2)
    t = np.full((8, 6), 50.0)
    t[2, 4] = np.inf
    with pytest.raises(IdentificationError, match="run 3: T_5 is infinite"):
        _dataset(t_meas_c=t)
    v2 = np.ones((8, 6))
    v2[0, 2] = -0.5
    with pytest.raises(IdentificationError, match=r"run 1: V_3 must be >= 0 \(a mean square\)"):
        _dataset(mean_sq_velocity=v2)


def test_temperatures_no_factory_has_are_refused_by_run_and_column():
    """Review 16: a campaign with T = 5000 °C or T_amb = −300 °C was stored and failed only in the
    identification job."""
    t = np.full((8, 6), 50.0)
    t[3, 1] = 5000.0
    with pytest.raises(IdentificationError, match="run 4: T_2 is 5000 °C, outside"):
        _dataset(t_meas_c=t)
    with pytest.raises(IdentificationError, match="run 1: t_amb_c is -300 °C, outside"):
        _dataset(t_amb_c=np.r_[-300.0, np.full(7, 20.0)])


def test_a_json_dataset_with_a_key_twice_or_a_number_no_float_holds_is_refused():
    """Review 16b: a run with "T" twice was stored (the last won); a 400-digit duration was a 500."""
    import json

    d = json.loads(_dataset().to_json())
    d["runs"][0]["duration_s"] = int("9" * 400)
    with pytest.raises(IdentificationError, match=r"runs\[0\]\.duration_s: an integer of 400 digits"):
        ThermalDataset.from_json(json.dumps(d))
    text = _dataset().to_json().replace('"T":', '"T": [1], "T":', 1)
    with pytest.raises(IdentificationError, match="'T' appears twice"):
        ThermalDataset.from_json(text)


def test_a_measured_temperature_below_ambient_is_refused():
    t = np.full((8, 6), 50.0)
    t[4, 0] = 10.0
    with pytest.raises(IdentificationError, match="run 5: T_1 = 10 °C is not above the ambient"):
        identify(_dataset(t_meas_c=t))


def test_csv_problems_are_named(tmp_path):
    good = _dataset().to_csv()
    missing = tmp_path / "missing.csv"
    missing.write_text(good.replace(",V_3", ",X_3"))
    with pytest.raises(IdentificationError, match="missing V_3"):
        ThermalDataset.read(missing)
    lines = good.splitlines()
    cells = lines[4].split(",")
    cells[4] = "abc"
    lines[4] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines))
    with pytest.raises(IdentificationError, match="run 2: I_2 is not a number"):
        ThermalDataset.read(bad)
    with pytest.raises(IdentificationError, match="must end in .csv or .json"):
        (tmp_path / "x.txt").write_text("x")
        ThermalDataset.read(tmp_path / "x.txt")
    ragged = _dataset().to_dict()
    ragged["runs"][1]["V"] = [1.0, 2.0]
    with pytest.raises(IdentificationError, match="shapes"):
        ThermalDataset.from_dict(ragged)


def test_a_joint_that_never_moves_is_refused_as_unidentifiable():
    v2 = np.random.default_rng(1).uniform(0.1, 5, (8, 6))
    v2[:, 1] = 0.0
    with pytest.raises(IdentificationError, match="point_1: design: V_2 is zero in every run"):
        identify(_dataset(mean_sq_velocity=v2))


def test_fit_point_matches_ordinary_least_squares_and_its_covariance():
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(1e3, 2e4, 40), rng.uniform(0, 5, 40), np.ones(40)])
    theta = np.array([2e-3, 3.0, 15.0])
    y = x @ theta + rng.normal(0, 0.3, 40)
    fit = fit_point(x, y)
    ols, rss, *_ = np.linalg.lstsq(x, y, rcond=None)
    np.testing.assert_allclose(fit.theta, ols, rtol=1e-9)
    np.testing.assert_allclose(fit.cov, rss[0] / 37 * np.linalg.inv(x.T @ x), rtol=1e-8)
    assert fit.dof == 37 and 0.99 < fit.r2 < 1


def test_held_out_error_with_few_runs_falls_back_to_leave_one_out():
    rng = np.random.default_rng(4)
    ds = _dataset(k=6, seed=4)
    ds = ThermalDataset(
        ds.mean_sq_torque,
        ds.mean_sq_velocity,
        ds.t_amb_c,
        ds.t_amb_c[:, None] + rng.uniform(10, 30, (6, 6)),
        ds.duration_s,
    )
    r = identify(ds)
    assert "6-fold" in r.heldout_method and r.heldout_error.shape == (6, 6)
    r5 = identify(ds.subset(range(5)))
    assert r5.mean_rel_error is None and math.isnan(r5.A.stderr[0, 0])
    assert r5.to_dict()["parameters"]["A"]["stderr"][0][0] is None
