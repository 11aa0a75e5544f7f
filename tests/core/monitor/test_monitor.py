"""The production monitor: stabilised estimate after 1 h, alarms before the truth passes T_max, the offset."""

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from thermopt_core.cell import CycleCommand, builtin_task
from thermopt_core.cell.ambient import AmbientProfile
from thermopt_core.errors import InvalidInput
from thermopt_core.monitor import MonitorConfig, build_monitor, summarize
from thermopt_core.thermal.defaults import default_thermal_model


def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "thermopt_core.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("task", ["pick_and_place", "load_unload"])
def test_stabilised_estimate_after_one_hour_from_cold_within_1k(task):
    mon = build_monitor(builtin_task(task), config=MonitorConfig(hours=1.05), seed=3)
    mon.run()
    out = summarize(mon)
    assert abs(out["stabilized_estimate_error_k_at_1h"]) <= 1.0
    at_1h = next(s for s in mon.history.samples if s.t_h >= 1.0)
    # The band (1.96σ) holds the truth.
    err = np.abs(np.asarray(at_1h.stabilized_c) - np.asarray(at_1h.true_stabilized_c))
    assert np.all(err <= np.asarray(at_1h.band_k))


def _edge_model(task_name: str, headroom_k: float):
    """The default model with T_max ``headroom_k`` above the model's stabilised temperature of the task."""
    probe = build_monitor(builtin_task(task_name), config=MonitorConfig(hours=0.02), seed=0)
    probe.step()
    t_max = float(np.max(probe.last_estimate.model_c)) + headroom_k
    return default_thermal_model().with_limits(t_max_c=t_max)


def test_ambient_ramp_alarm_comes_30_min_before_the_truth_passes_t_max():
    thermal = _edge_model("pick_and_place", 1.5)
    mon = build_monitor(
        builtin_task("pick_and_place"),
        ambient=AmbientProfile.ramp(25.0, 8.0, 2.0, 4.0),
        config=MonitorConfig(hours=6.0),
        seed=1,
        thermal=thermal,
    )
    mon.run()
    out = summarize(mon)
    assert out["true_cross_t_h"] is not None  # the scenario does overheat without re-optimisation
    first = min(a["t_h"] for a in out["alarms"] if a["kind"] == "stabilized_above_limit")
    assert first <= out["true_cross_t_h"] - 0.5
    assert first >= 2.0  # not before the ambient started to rise: the cycle had 1.5 K of room


def test_constant_ambient_with_room_raises_no_alarm():
    thermal = _edge_model("pick_and_place", 3.0)
    mon = build_monitor(
        builtin_task("pick_and_place"), config=MonitorConfig(hours=3.0), seed=2, thermal=thermal
    )
    mon.run()
    assert summarize(mon)["alarms"] == []


@pytest.mark.parametrize("task", ["pick_and_place", "simple"])
def test_a_cell_inside_its_limit_by_less_than_the_estimate_error_raises_no_alarm(task):
    """T_max 0.9 K above the plant's true stabilised temperature on every point — where an optimised
    answer sits — gives no over-limit alarm at the default confidence; the estimate alone (0.5) alarms."""
    probe = build_monitor(builtin_task(task), config=MonitorConfig(hours=0.02), seed=0)
    probe.step()
    truth = np.asarray(probe.history.samples[-1].true_stabilized_c)
    thermal = default_thermal_model().with_limits(t_max_c=(truth + 0.9).tolist())

    def over_limit_alarms(confidence):
        cfg = MonitorConfig(hours=3.0, alarm_confidence=confidence)
        mon = build_monitor(builtin_task(task), config=cfg, seed=2, thermal=thermal)
        mon.run()
        return [a for a in mon.history.alarms if a.kind == "stabilized_above_limit"]

    assert over_limit_alarms(0.95) == []
    assert over_limit_alarms(0.5)  # the rule the default replaces: the same run alarms


def test_a_model_error_no_torque_shows_is_an_offset_drift():
    # The model believes the brakes heat 6 K less than they do: the measured transient shows the offset.
    base = default_thermal_model()
    wrong = replace(base, gamma=base.gamma - 6.0)
    mon = build_monitor(
        builtin_task("pick_and_place"), config=MonitorConfig(hours=2.0), seed=4, thermal=wrong
    )
    mon.run()
    kinds = {a.kind for a in mon.history.alarms}
    assert "offset_drift" in kinds
    assert np.all(np.asarray(mon.history.samples[-1].offset_k) > 3.0)


def test_monitor_cli_json_fields_and_bad_input():
    r = _run_cli("monitor", "--task", "simple", "--hours", "1.1", "--ambient-c", "22", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("alarms", "true_cross_t_h", "stabilized_estimate_error_k_at_1h"):
        assert key in out
    assert "true_max_c_after_reoptimise" not in out
    for args, field in (
        (("--hours", "-1"), "--hours"),
        (("--ramp-hours", "0", "--ambient-ramp", "3"), "--ramp-hours"),
        (("--settings", "/nonexistent.json"), "--settings"),
        (("--ambient-c", "nan"), "--ambient-c"),
        (("--alarm-confidence", "1"), "--alarm-confidence"),
        (("--alarm-confidence", "0.2"), "--alarm-confidence"),
    ):
        bad = _run_cli("monitor", "--task", "simple", *args)
        assert bad.returncode == 2 and field in bad.stderr and "Traceback" not in bad.stderr


def test_monitor_refuses_the_settings_of_another_task(tmp_path):
    """An export records the task it was optimised for; another task's settings (a review ran a
    wrist task's answer on a hotter one: T_max crossed at 3 h) are refused naming --settings."""
    export = {
        "result": {
            "task": "pick_and_place",
            "command": {"motions": []},
            "x_best": [-0.2],  # a uniform answer: ln f
            "problem": "uniform",
            "t_max_c": [80.0] * 6,
        }
    }
    path = tmp_path / "other.json"
    path.write_text(json.dumps(export))
    bad = _run_cli("monitor", "--task", "simple", "--settings", str(path), "--hours", "1")
    assert bad.returncode == 2 and "--settings" in bad.stderr and "'pick_and_place'" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_warmup_view_of_nominal_and_faster_cycles():
    from thermopt_core.cell import SimulatedCell
    from thermopt_core.monitor import warmup_view
    from thermopt_core.thermal.defaults import default_identification_report
    from thermopt_core.thermal.transient_defaults import default_transient_model

    thermal = default_thermal_model()
    sigma = np.asarray(default_identification_report()["sigma_k"])
    cell = SimulatedCell(builtin_task("simple"), seed=0, settings=None)
    m = cell.execute()
    view = warmup_view(thermal, default_transient_model(), m.t, m.torque, m.qd, sigma, hours=8.0)
    temp = np.asarray(view["temperature_c"])
    assert temp.shape == (481, 6) and np.allclose(temp[0], thermal.t_amb_c)
    assert np.all(np.abs(temp[-1] - np.asarray(view["stabilized_c"])) < 1.0)  # 8 h: within 1 K
    assert all(1.0 < h < 8.0 for h in view["time_to_within_h"])
    band = np.asarray(view["band_k"])
    assert np.all(band[0] == 0) and np.all(band[-1] > 1.0)
    with pytest.raises(ValueError, match="hours"):
        warmup_view(thermal, default_transient_model(), m.t, m.torque, m.qd, sigma, hours=0)


def test_a_small_overheat_the_forecast_hides_alarms_when_the_temperature_passes_t_max():
    """0.15 K over in truth: the forecast's lower bound (here at 0.99) never clears T_max − margin,
    but the filtered temperature passing T_max raises the alarm (a review's cells 0.1–0.4 K over
    ran 8 h without one at 0.95)."""
    probe = build_monitor(builtin_task("pick_and_place"), config=MonitorConfig(hours=0.02), seed=0)
    probe.step()
    truth = np.asarray(probe.history.samples[-1].true_stabilized_c)
    base = default_thermal_model()
    # (a point whose truth lies under the model's floor T_amb + γ cannot bind: its limit above it)
    thermal = base.with_limits(t_max_c=np.maximum(truth - 0.15, base.t_amb_c + base.gamma + 1.0).tolist())
    cfg = MonitorConfig(hours=6.0, alarm_confidence=0.99)
    mon = build_monitor(builtin_task("pick_and_place"), config=cfg, seed=2, thermal=thermal)
    mon.run()
    out = summarize(mon)
    assert out["true_cross_t_h"] is not None
    over = [a for a in mon.history.alarms if a.kind == "stabilized_above_limit"]
    assert over and "already above T_max" in over[0].message
    assert over[0].t_h <= out["true_cross_t_h"] + 0.5


def test_a_reoptimisation_that_finds_nothing_runs_the_gentlest_settings_not_the_tasks_own():
    """With nothing feasible in its budget the re-optimisation used to hand the cell the task's own
    settings — on a task whose own cycle is over T_max, the hottest of all (a review: 125 °C)."""
    from thermopt_core.optimize.problems import BangZeroBangTuning
    from thermopt_core.robot import default_rx90

    base = default_thermal_model()
    # 2 K above the model's floor T_amb + γ: 0.5 K of budget once the re-optimisation's margins are off.
    thermal = base.with_limits(t_max_c=(base.t_amb_c + base.gamma + 2.0).tolist())
    task = builtin_task("pick_and_place")
    mon = build_monitor(task, config=MonitorConfig(hours=1.0, reoptimise_cycles=6), seed=1, thermal=thermal)
    mon.step()
    rec = mon.reoptimise()
    gentlest = BangZeroBangTuning(task, default_rx90(), mon.corrected_model()).slowest_command()
    assert "gentlest settings" in rec.stop_reason and math.isnan(rec.cycle_time_after_s)
    assert mon.command == gentlest and mon.command != CycleCommand.nominal()


@pytest.mark.parametrize(
    "edit, field",
    [
        ({"x_best": None}, "result.x_best"),
        ({"x_best": ["a"]}, "result.x_best"),
        ({"x_best": [float("nan")] * 3}, "result.x_best"),
        ({"x_best": [100.0, 100.0]}, "result.x_best has 2 values"),
        ({"problem": "two-level"}, "result.x_best has 6 values"),
        ({"t_max_c": [1000.0] * 6}, "result.t_max_c"),
        ({"t_max_c": [80.0] * 3}, "result.t_max_c has 3 values"),
    ],
)
def test_an_edited_export_is_refused_naming_its_field(tmp_path, edit, field):
    """Edited exports used to pass and fail hours into production (exit 1 at the first
    re-optimisation), or at once with an internal error; a T_max of 1000 °C was taken as is."""
    export = {
        "result": {
            "task": "simple",
            "command": {"motions": []},
            "x_best": [100.0] * 6,  # the simple task's two motions
            "problem": "bzb",
            "t_max_c": [80.0] * 6,
        }
    }
    export["result"].update(edit)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(export))
    bad = _run_cli("monitor", "--task", "simple", "--settings", str(path), "--hours", "0.05")
    assert bad.returncode == 2 and field in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_a_cycle_over_a_hard_limit_raises_a_limit_event_alarm():
    """The monitor watched only temperatures: a task over J2's peak torque in every cycle ran 8 h
    with "no alarm" (review, session 12). The controller's events now raise one alarm per motion."""
    from thermopt_core.cell import load_task

    # J2 swung with a 12 kg part declared as 2 kg: its weight alone is inside J2's peak (a part no
    # joint can hold is refused at submission), its swing at 100 % is not (391 N·m)
    poses = {"a": [-1.0, -1.2, -0.7, 0, -0.6, 0], "b": [1.0, -0.3, -0.7, 0, -0.6, 0]}
    doc = {
        "name": "over_peak",
        "poses": poses,
        "start": "a",
        "cycle": [
            {
                "kind": "gripper",
                "action": "grip",
                "mass_kg": 12.0,
                "declared_mass_kg": 2.0,
                "duration_s": 0.3,
            },
            {
                "kind": "motion",
                "name": "carry",
                "target": "b",
                "descriptor": {"accel": 100, "vel": 100, "decel": 100},
            },
            {"kind": "gripper", "action": "release", "duration_s": 0.3},
            {
                "kind": "motion",
                "name": "back",
                "target": "a",
                "descriptor": {"accel": 100, "vel": 100, "decel": 100},
            },
        ],
    }
    mon = build_monitor(load_task(doc), config=MonitorConfig(hours=0.2), seed=0)
    mon.run()
    limit = [a for a in mon.history.alarms if a.kind == "limit_event"]
    assert limit and limit[0].point == "carry" and "hard limit" in limit[0].message
    assert len(limit) == len({a.point for a in limit})  # once per motion while it goes on
    assert json.loads(json.dumps(summarize(mon)["alarms"]))  # no NaN in what the API stores


def test_a_trend_carried_past_any_budget_does_not_end_the_run():
    """`monitor --task simple --hours 3 --ambient-ramp 20 --ramp-start-h 1 --ramp-hours 1
    --reoptimise` stopped with exit 2 at 1.7 h (review 15): the trend carried 1.5 h forward put the
    target ambient at 69 °C, where T_max − margin is under T_amb + γ, and the model's error escaped
    the re-optimisation. Shorter horizons are tried, and if none leaves a budget the gentlest
    settings run."""
    from thermopt_core.cell.ambient import AmbientRamp

    ambient = AmbientProfile(ramps=(AmbientRamp(start_h=1.0, duration_h=1.0, delta_k=20.0),))
    config = MonitorConfig(hours=3.0, reoptimise=True, reoptimise_cycles=6)
    mon = build_monitor(builtin_task("simple"), ambient=ambient, config=config, seed=0)
    mon.run()
    first = mon.history.reoptimisations[0]
    # the lookahead's forecast (the review's 69 °C was lookahead + cooldown)
    assert first.t_amb_c < 55.0 and math.isfinite(first.cycle_time_after_s), first


def test_monitor_refuses_an_export_without_an_answer(tmp_path):
    """An infeasible run's export listed the task's own settings (1.2 K over T_max in a review) and
    the monitor ran them without a word; it now says there is nothing to run."""
    export = {"result": {"command": {"motions": []}, "x_best": [], "problem": "bzb", "t_max_c": [80.0] * 6}}
    export["result"]["status"] = "infeasible"
    path = tmp_path / "none.json"
    path.write_text(json.dumps(export))
    bad = _run_cli("monitor", "--task", "simple", "--settings", str(path), "--hours", "1")
    assert bad.returncode == 2 and "holds no answer" in bad.stderr and "'infeasible'" in bad.stderr


def test_monitor_takes_an_answer_that_is_the_tasks_own_settings():
    """Review 17: a two-level run whose answer is the uniform derating at factor 1 (the task's own
    settings, measured inside every limit) exported an empty command and x_best, and the monitor
    refused it as "no answer"."""
    from thermopt_core.monitor import SettingsExport

    result = {"command": {"motions": []}, "x_best": [], "problem": "two-level", "t_max_c": [80.0] * 6}
    result |= {"status": "budget", "best_cycle": 7, "answer_source": "uniform"}
    settings = SettingsExport.from_dict({"result": result})
    assert not settings.command.motions
    assert settings.problem == "bzb" and settings.x is None  # re-optimised from the task's own
    for status, best in (("infeasible", 7), ("budget", None)):
        with pytest.raises(InvalidInput, match="holds no answer"):
            SettingsExport.from_dict({"result": result | {"status": status, "best_cycle": best}})


def test_a_setting_chosen_for_a_forecast_is_relaxed_once_the_ambient_falls_back():
    """Review 15: a re-optimisation at 1.78 h targeted the ramp's trend carried forward (48.9 °C);
    the ramp stopped at 45 °C and the slower setting ran for the rest of the shift. Once the forecast
    is ``relax_k`` under the ambient the running setting was chosen for, it is re-optimised again."""
    from thermopt_core.cell.ambient import AmbientRamp

    ambient = AmbientProfile(ramps=(AmbientRamp(start_h=1.0, duration_h=1.0, delta_k=20.0),))
    config = MonitorConfig(hours=3.5, reoptimise=True, reoptimise_cycles=12)
    mon = build_monitor(builtin_task("simple"), ambient=ambient, config=config, seed=0)
    mon.run()
    recs = mon.history.reoptimisations
    relaxed = [(a, b) for a, b in zip(recs, recs[1:], strict=False) if b.stop_reason.startswith("relaxed")]
    assert relaxed, [r.stop_reason for r in recs]
    before, after = relaxed[0]
    assert after.t_amb_c <= before.t_amb_c - config.relax_k
    assert after.cycle_time_after_s < after.cycle_time_before_s  # faster than the setting it replaced
    assert all(max(s.true_c) <= 80.0 for s in mon.history.samples if s.true_c)  # and never over T_max
