"""``--export`` paths: checked before the run, a dot in the stem is no suffix."""

from pathlib import Path

import pytest

from thermopt_core.cli import UsageError
from thermopt_core.cli.optimize import export_paths


def test_a_dot_in_the_stem_is_kept(tmp_path):
    json_path, csv_path = export_paths(tmp_path / "line3.cell2")
    assert json_path == tmp_path / "line3.cell2.json" and csv_path == tmp_path / "line3.cell2.csv"


@pytest.mark.parametrize("typed", ["result.json", "result.csv", "result.JSON"])
def test_a_typed_json_or_csv_suffix_is_dropped(tmp_path, typed):
    json_path, csv_path = export_paths(tmp_path / typed)
    assert json_path.name == "result.json" and csv_path.name == "result.csv"


def test_a_missing_directory_is_refused_naming_the_option(tmp_path):
    with pytest.raises(UsageError, match=r"--export: directory .*nowhere.* does not exist"):
        export_paths(tmp_path / "nowhere" / "result")


def test_a_file_as_directory_is_refused(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UsageError, match="--export"):
        export_paths(tmp_path / "afile" / "result")


def test_a_directory_in_place_of_the_output_is_refused(tmp_path):
    (tmp_path / "result.json").mkdir()
    with pytest.raises(UsageError, match="is a directory"):
        export_paths(tmp_path / "result")


def test_relative_stem_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert export_paths(Path("line3.cell2"))[0] == Path("line3.cell2.json")


def test_an_existing_directory_as_the_stem_is_refused(tmp_path):
    """``--export /tmp`` would write /tmp.json beside the directory: refused, with an example."""
    with pytest.raises(UsageError, match="names a directory, not a file stem"):
        export_paths(tmp_path)


@pytest.mark.parametrize("bad", ["-1", "4294967296", "x"])
def test_a_seed_outside_numpys_range_exits_2(bad):
    from thermopt_core.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "--task", "simple", "--cycles", "1", "--seed", bad])
    assert exit_.value.code == 2


def test_an_export_without_an_answer_lists_no_motions(tmp_path):
    """A run with no answer exported the task's own settings as its motions (review 15: 1.2 K over
    T_max, run by the monitor as if they were one)."""
    import json
    import subprocess
    import sys

    from tests.core.cell.test_task import _held_only

    doc = _held_only(16.0, declared=3.0)  # held over J2's peak: no factor keeps every limit
    doc["cycle"][0]["com_offset_m"] = 0.0
    task = tmp_path / "held.json"
    task.write_text(json.dumps(doc))
    stem = tmp_path / "run"
    (tmp_path / "run.csv").write_text("t,q1\n0,0\n")  # an earlier run's, which must not stand
    args = [
        "optimize",
        "--task",
        str(task),
        "--method",
        "uniform",
        "--max-cycles",
        "10",
        "--export",
        str(stem),
    ]
    r = subprocess.run(
        [sys.executable, "-m", "thermopt_core.cli", *args], capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "run.json").read_text())
    assert out["result"]["status"] == "infeasible" and out["result"]["x_best"] == []
    assert out["motions"] == []
    # no trajectory of a non-answer (review 20 L1: the CSV held the task's own motions)
    assert not (tmp_path / "run.csv").exists() and "run.csv not written" in r.stderr


def test_an_export_whose_answer_is_the_uniform_derating_lists_its_motions(tmp_path):
    """Review 18: where the uniform derating's settings stand as bzb's answer the pipeline empties
    x_best, and the export listed no motions (status `converged`); the service refused to monitor
    that answer. The answer is a measured best cycle of a run that is not infeasible."""
    import json
    import subprocess
    import sys

    from thermopt_core.optimize.results import has_answer

    task = Path(__file__).parent / "data" / "twice_gripped.json"
    stem = tmp_path / "twice"
    args = ["optimize", "--task", str(task), "--method", "bzb", "--max-cycles", "60", "--seed", "10"]
    out = subprocess.run(
        [sys.executable, "-m", "thermopt_core.cli", *args, "--export", str(stem), "--json"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "twice.json").read_text())
    assert doc["result"]["answer_source"] == "uniform" and doc["result"]["x_best"] == []
    assert has_answer(doc["result"])
    assert len(doc["motions"]) == len(doc["result"]["command"]["motions"]) == 3
    assert all({"accel_pct", "vel_pct", "decel_pct", "payload_kg"} <= set(m) for m in doc["motions"])
    assert not has_answer(doc["result"] | {"status": "infeasible"})
    assert not has_answer(doc["result"] | {"best_cycle": None})


def test_an_infeasible_run_names_the_point_over_at_the_slowest_settings():
    """Review 20 L1: a J1 shuttle at T_max 48 was blamed on J1 (hottest at the task's own settings,
    and cooled by slowing down), where J5, held against gravity, stays over at 5/5/5 %."""
    from pathlib import Path

    from thermopt_core.cell import SimulatedCell, task_from_name_or_file
    from thermopt_core.cli.optimize import _still_over_when_slowest
    from thermopt_core.optimize.pipeline import make_problem
    from thermopt_core.robot import default_rx90
    from thermopt_core.thermal.defaults import default_thermal_model

    task = task_from_name_or_file(str(Path(__file__).parent / "data" / "r20_lowtmax.json"))
    cold = default_thermal_model().with_limits(t_max_c=48.0)
    problem = make_problem("uniform", task, default_rx90(), cold)
    point, temp = _still_over_when_slowest(SimulatedCell(task, thermal_model=cold, seed=1), problem)
    assert point == 4 and 48.0 < temp < 48.5  # J5, not J1
    warm = default_thermal_model().with_limits(t_max_c=55.0)
    problem = make_problem("uniform", task, default_rx90(), warm)
    assert _still_over_when_slowest(SimulatedCell(task, thermal_model=warm, seed=1), problem) is None
