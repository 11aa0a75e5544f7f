"""The task-level CLI: profile, simulate, optimize (JSON fields and exit codes)."""

import json
import subprocess
import sys

import pytest


def _run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "thermopt_core.cli", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize("generator", ["bzb", "analytic", "spline"])
def test_profile_json(generator):
    r = _run("profile", "--task", "simple", "--generator", generator, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["generator"] == generator and out["duration_s"] > 0
    assert len(out["predicted_temperature_c"]) == 6 and len(out["t_max_c"]) == 6
    if generator == "spline":  # the solver's status and the stretch applied after it (1: none)
        assert out["status"] in ("optimal", "repaired", "iteration_limit", "solver_stopped")
        assert out["stretch"] >= 1.0 and (out["status"] == "repaired") == (out["stretch"] > 1.0)


def test_profile_spline_is_faster_than_bzb_and_analytic_matches_spline():
    res = {
        g: json.loads(_run("profile", "--task", "simple", "--generator", g, "--json").stdout)
        for g in ("bzb", "analytic", "spline")
    }
    assert res["spline"]["duration_s"] < res["bzb"]["duration_s"]
    # the analytic optimum ignores the velocity limit the spline respects: never slower than it
    assert res["analytic"]["duration_s"] <= res["spline"]["duration_s"] * (1 + 1e-3)


def test_profile_analytic_refuses_multi_axis_motions():
    r = _run("profile", "--task", "pick_and_place", "--generator", "analytic")
    assert r.returncode == 2 and "one joint" in r.stderr and "Traceback" not in r.stderr


def test_profile_reports_its_knot_chain_and_checks_the_refinement_target():
    # simple's motion repeated alone is thermally bound: refined too (session 16), the chain says so
    out = json.loads(_run("profile", "--task", "simple", "--generator", "spline", "--json").stdout)
    assert out["knot_chain"] == [30, 120] and out["knots"] == 30
    fixed = _run("profile", "--task", "simple", "--generator", "spline", "--limit-bound-knots", "0", "--json")
    fixed = json.loads(fixed.stdout)
    assert fixed["knot_chain"] == [30] and fixed["knots"] == 30 and out["duration_s"] <= fixed["duration_s"]
    r = _run("profile", "--task", "simple", "--limit-bound-knots", "2")
    assert r.returncode == 2 and "--limit-bound-knots" in r.stderr and "Traceback" not in r.stderr


def test_profile_says_it_plans_with_the_declared_payload():
    """Review 17: on a part declared 1 kg and truly 8 kg the profile reported `optimal`, torque
    ratio 0.906, without saying it planned with the 1 kg (the true part: 1.32× the J2 peak).
    pick_and_place_6kg's transfer carries a 6 kg part declared as none."""
    out = _run("profile", "--task", "pick_and_place_6kg", "--motion", "1", "--generator", "bzb")
    assert out.returncode == 0, out.stderr
    assert "planned with the declared payload: 0 kg" in out.stdout and "the part is 6 kg" in out.stdout
    data = json.loads(_run("profile", "--task", "pick_and_place_6kg", "--motion", "1", "--json").stdout)
    assert data["payload_kg"] == 0.0 and data["true_payload_kg"] == 6.0
    plain = _run("profile", "--task", "pick_and_place_6kg", "--motion", "0", "--generator", "bzb")
    assert "planned with the declared payload: 0 kg" in plain.stdout and "note:" not in plain.stdout


def test_profile_bad_motion_index():
    r = _run("profile", "--task", "simple", "--motion", "7")
    assert r.returncode == 2 and "--motion" in r.stderr


def test_simulate_json():
    r = _run("simulate", "--task", "pick_and_place_6kg", "--cycles", "2", "--seed", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out["cycles"]) == 2
    c = out["cycles"][1]
    assert c["cycle_time_s"] > 0 and len(c["true_stabilized_temperature_c"]) == 6
    assert len(c["predicted_stabilized_temperature_c"]) == 6


def test_simulate_bad_task_file(tmp_path):
    f = tmp_path / "bad.json"
    f.write_text('{"name": "x", "start": "home", "cycle": []}')
    r = _run("simulate", "--task", str(f))
    assert r.returncode == 2 and "cycle:" in r.stderr and "Traceback" not in r.stderr
    f.write_text(
        '{"name": "x", "start": "nowhere", "cycle": [{"kind": "motion", "target": [0, 0, 0, 0, 0, 0]}]}'
    )
    r = _run("simulate", "--task", str(f))
    assert r.returncode == 2 and "start: unknown pose 'nowhere'" in r.stderr


def test_optimize_json_and_export(tmp_path):
    stem = tmp_path / "result"
    r = _run("optimize", "--task", "simple", "--max-cycles", "12", "--json", "--export", str(stem))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in (
        "nominal_cycle_time_s",
        "optimized_cycle_time_s",
        "gain",
        "cycles",
        "true_stabilized_temperature_c",
        "t_max_c",
        "violations",
    ):
        assert key in out
    assert out["optimized_cycle_time_s"] < out["nominal_cycle_time_s"] and out["cycles"] == 12
    assert json.loads(stem.with_suffix(".json").read_text())["motions"][0]["generator"] == "bzb"
    assert stem.with_suffix(".csv").read_text().startswith("motion,t_s,q1_rad")


def test_optimize_bad_cycles():
    r = _run("optimize", "--task", "simple", "--max-cycles", "0")
    assert r.returncode == 2 and "--max-cycles" in r.stderr


def test_optimize_bad_start_refinements():
    r = _run("optimize", "--task", "simple", "--start-refinements", "-1")
    assert r.returncode == 2 and "--start-refinements" in r.stderr and "Traceback" not in r.stderr


def test_simulate_t_max_overrides_every_point():
    r = _run("simulate", "--task", "simple", "--cycles", "1", "--t-max", "52", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["t_max_c"] == [52.0] * 6
    cycle = out["cycles"][0]
    margin = [52.0 - t for t in cycle["true_stabilized_temperature_c"]]
    assert cycle["true_margin_k"] == pytest.approx(margin)


@pytest.mark.parametrize("value", ["20", "nan", "inf", "150"])
def test_t_max_below_the_floor_or_not_finite_exits_2(value):
    for command in ("simulate", "optimize"):
        r = _run(command, "--task", "simple", "--t-max", value)
        assert r.returncode == 2 and "--t-max" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("flag", [["--penalty", "quadratic"], ["--solver", "cobyla"], ["--no-baseline"]])
def test_a_flag_that_does_not_apply_to_uniform_exits_2(flag):
    """Review 20, L3: --penalty, --solver, --no-baseline exited 0 with --method uniform, changing nothing."""
    r = _run("optimize", "--task", "simple", "--method", "uniform", *flag)
    assert r.returncode == 2 and flag[0] in r.stderr and "uniform" in r.stderr and "Traceback" not in r.stderr


def test_export_into_a_missing_directory_fails_before_the_run(tmp_path):
    # load_unload with 5000 cycles would run for many minutes: failing fast shows no run started.
    stem = tmp_path / "missing" / "result"
    r = _run("optimize", "--task", "load_unload", "--max-cycles", "5000", "--export", str(stem), timeout=60)
    assert r.returncode == 2 and "--export" in r.stderr and "missing" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_export_keeps_a_dot_in_the_stem(tmp_path):
    stem = tmp_path / "line3.cell2"
    r = _run("optimize", "--task", "simple", "--max-cycles", "6", "--json", "--export", str(stem))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "line3.cell2.json").read_text())["motions"]
    assert (tmp_path / "line3.cell2.csv").read_text().startswith("motion,t_s")
    assert not (tmp_path / "line3.json").exists()


def test_optimize_uniform_method(tmp_path):
    stem = tmp_path / "uniform"
    r = _run("optimize", "--task", "simple", "--method", "uniform", "--json", "--export", str(stem))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["method"] == "uniform" and out["penalty"] is None
    assert out["cycles"] <= 20 and out["optimized_cycle_time_s"] < out["nominal_cycle_time_s"]
    assert out["status"] == "converged" and "bracket" in out["stop_reason"]
    descriptors = json.loads(stem.with_suffix(".json").read_text())["motions"]
    # one factor: every motion's accel and decel scaled alike from the same nominal (30/40/30 %)
    assert len({round(d["accel_pct"] / 30.0, 9) for d in descriptors}) == 1


def test_export_where_the_file_system_refuses_fails_before_the_run(tmp_path):
    """/proc passes os.access but refuses the file: the run used to complete, then exit 1 and lose
    its results. It now fails at once, leaving no file behind where there was none."""
    r = _run("optimize", "--task", "load_unload", "--max-cycles", "5000", "--export", "/proc/x", timeout=60)
    assert r.returncode == 2 and "--export: cannot write '/proc/x.json'" in r.stderr and r.stdout == ""
    stem = tmp_path / "ok"
    r = _run(
        "optimize", "--task", "simple", "--max-cycles", "6", "--export", str(stem), "--method", "uniform"
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "ok.json").stat().st_size > 0


def test_a_huge_or_deeply_nested_task_exits_2_naming_the_field(tmp_path):
    """1e200 rad passed the finite check and ended in an internal error (exit 1); so did a task
    file nested thousands deep (RecursionError)."""
    from thermopt_core.cell import builtin_task
    from thermopt_core.cell.generate import task_json

    task = json.loads(task_json(builtin_task("simple")))
    name = next(iter(task["poses"]))
    task["poses"][name][5] = 1e200
    path = tmp_path / "huge.json"
    path.write_text(json.dumps(task))
    r = _run("simulate", "--task", str(path))
    assert r.returncode == 2 and f"poses.{name}[5]" in r.stderr and "100" in r.stderr, r.stderr
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    r = _run("simulate", "--task", str(deep))
    assert r.returncode == 2 and "nested too deeply" in r.stderr and "Traceback" not in r.stderr
