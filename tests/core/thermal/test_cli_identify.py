import json
import subprocess
import sys

import numpy as np

from thermopt_core.cli import main


def _run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "thermopt_core.cli", "identify", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


def test_identify_json_has_the_documented_fields(tmp_path):
    data = tmp_path / "runs.csv"
    r = _run("--runs", "12", "--seed", "3", "--json", "--save-data", str(data))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["runs"] == 12
    for key in ("A", "B", "gamma"):
        assert len(out["parameters"][key]["ci95"]) == 2
    assert len(out["r2"]) == 6 and out["mean_rel_error"] > 0 and out["max_rel_error"] >= out["mean_rel_error"]
    # The saved data identify to the same model.
    again = _run("--data", str(data), "--seed", "3", "--json")
    assert again.returncode == 0, again.stderr
    back = json.loads(again.stdout)
    np.testing.assert_allclose(back["parameters"]["A"]["value"], out["parameters"]["A"]["value"], rtol=1e-12)


def test_identify_human_output_is_a_table():
    r = _run("--runs", "12")
    assert r.returncode == 0, r.stderr
    assert "A_11" in r.stdout and "γ_6" in r.stdout and "held-out relative error" in r.stdout


def test_bad_input_exits_2_naming_the_problem(tmp_path, capsys):
    r = _run("--runs", "3")
    assert r.returncode == 2 and "need at least 5 runs" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("run,duration_s,t_amb_c,I_1,V_1,T_1\n1,21600,22,100,1,40\n2,21600,22,nan,1,41\n")
    for args, message in (
        (["--data", str(bad)], "run 2: I_1 is NaN"),
        (["--data", str(tmp_path / "missing.json")], "is not a file"),
        (["--data", str(bad), "--runs", "12"], "--runs: not used with --data"),
        (["--runs", "0"], "--runs: must be >= 1"),
    ):
        assert main(["identify", *args]) == 2
        err = capsys.readouterr().err
        assert message in err, err


def test_identify_shows_the_prediction_band_per_point():
    r = _run("--runs", "30", "--seed", "4", "--confidence", "0.9")
    assert r.returncode == 0, r.stderr
    assert "prediction band" in r.stdout and "one-sided 90 % upper bound" in r.stdout
    rows = [line for line in r.stdout.splitlines() if line.startswith("J") and " motor " in line]
    band_rows = [line for line in rows if line.count("°C") == 2]
    assert len(band_rows) == 6
    j = _run("--runs", "30", "--seed", "4", "--json")
    band = json.loads(j.stdout)["prediction_band_near_limit"]
    assert band["confidence"] == 0.95 and len(band["sigma_k"]) == 6 and all(s > 0 for s in band["sigma_k"])
    plain = np.add(band["predicted_c"], np.multiply(band["one_sided_factor"], band["sigma_k"]))
    # The bound is the discrepancy term's: predicted + k·σ shifted by what it states.
    shift = np.asarray(band["discrepancy_shift_k"])
    assert np.all(np.isfinite(shift)) and np.any(shift != 0)
    np.testing.assert_allclose(band["upper_c"], plain + shift)
    assert json.loads(j.stdout)["model"]["uncertainty"]["model_error"] == "relative"


def test_bad_confidence_or_sensor_noise_exits_2():
    for args, message in (
        (["--confidence", "1.0"], "--confidence: must lie in [0, 1)"),
        (["--confidence", "nan"], "--confidence"),
        (["--sensor-noise", "-1"], "--sensor-noise"),
        (["--t-max", "10"], "--t-max"),
    ):
        r = _run("--runs", "12", *args)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
