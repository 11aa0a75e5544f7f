import json

import numpy as np
import pytest

from thermopt_core.cell import (
    BUILTIN_TASKS,
    Motion,
    TaskError,
    builtin_task,
    load_task,
    task_from_name_or_file,
)


@pytest.mark.parametrize("name", BUILTIN_TASKS)
def test_builtin_tasks_resolve_within_limits(rx90, name):
    task = builtin_task(name)
    motions = task.resolve(rx90)
    expected = {
        "simple": 2,
        "pick_and_place": 4,
        "pick_and_place_6kg": 4,
        "pick_and_place_9": 9,
        "load_unload": 18,
    }
    assert len(motions) == expected[name]
    # the cycle is closed: the last motion ends at the start
    np.testing.assert_allclose(motions[-1].path.end, task.pose(task.start))


def test_bang_zero_bang_parameter_counts_match_the_report():
    assert 3 * len(builtin_task("pick_and_place").motions) == 12
    assert 3 * len(builtin_task("load_unload").motions) == 54


def test_six_kg_part_is_not_declared_to_the_planner(rx90):
    moves = builtin_task("pick_and_place_6kg").resolve(rx90)
    transfer = moves[1]
    assert transfer.true_payload_kg == 6.0 and transfer.declared_payload_kg == 0.0
    assert moves[0].true_payload_kg == 0.0  # before the grip
    assert moves[2].true_payload_kg == 0.0  # after the release


def _simple():
    return json.loads(json.dumps(builtin_task("simple").model_dump()))


def _problems(data, rx90=None):
    with pytest.raises(TaskError) as err:
        task = load_task(data)
        task.resolve(rx90)
    return dict(err.value.problems)


def test_unknown_pose_is_named(rx90):
    d = _simple()
    d["cycle"][0]["target"] = "nowhere"
    probs = _problems(d)
    assert "cycle[0].target" in probs and "nowhere" in probs["cycle[0].target"]


def test_outside_joint_limits_is_named(rx90):
    d = _simple()
    d["poses"]["right"][0] = 3.0
    probs = _problems(d, rx90)
    assert "joint_1" in probs["cycle[0]"]


def test_a_via_point_on_its_neighbour_is_named_by_the_task_entry(rx90):
    """via ["b", "a", "b"] to "b": the task's via[2] and the target coincide (the path's own error
    counted path points, "via points 3 and 4", and named no field); the next motion is judged from
    the target all the same."""
    d = {
        "name": "via_dup",
        "poses": {"a": [0.0, -1.0, -1.2, 0.0, -0.8, 0.0], "b": [1.0, -0.8, -1.4, 0.0, -0.8, 0.0]},
        "start": "a",
        "cycle": [
            {"kind": "motion", "target": "b", "path": "via", "via": ["b", "a", "b"]},
            {"kind": "motion", "target": "a"},
        ],
    }
    probs = _problems(d, rx90)
    assert probs == {"cycle[0].via": "via[2] ('b') and the target are the same pose; remove one"}
    d["cycle"][0]["via"] = ["a", "b"]
    assert "the start and via[0] ('a')" in _problems(d, rx90)["cycle[0].via"]


def test_negative_time_is_named():
    d = _simple()
    d["cycle"][1]["duration_s"] = -0.5
    probs = _problems(d)
    assert "cycle[1].duration_s" in probs and "greater than or equal to 0" in probs["cycle[1].duration_s"]


def test_empty_cycle_is_refused():
    d = _simple()
    d["cycle"] = []
    assert "cycle" in _problems(d)


def test_cycle_of_pauses_only_is_refused():
    d = _simple()
    d["cycle"] = [{"kind": "pause", "duration_s": 1.0}]
    assert "at least one motion" in _problems(d)["cycle"]


def test_open_cycle_is_refused(rx90):
    d = _simple()
    d["cycle"] = d["cycle"][:2]
    assert "end where it starts" in _problems(d, rx90)["cycle"]


def test_unknown_field_and_kind_are_named():
    d = _simple()
    d["cycle"][0]["speed"] = 3
    assert "cycle[0].speed" in _problems(d)
    d = _simple()
    d["cycle"][1]["kind"] = "dance"
    assert any(k.startswith("cycle[1]") for k in _problems(d))


def test_bad_descriptor_and_json_are_named():
    d = _simple()
    d["cycle"][0]["descriptor"]["vel"] = 150
    assert "cycle[0].descriptor.vel" in _problems(d)
    with pytest.raises(TaskError, match="not valid JSON"):
        load_task("{not json")


def test_a_partial_descriptor_is_refused_and_none_is_val3s_default():
    d = _simple()
    d["cycle"][0]["descriptor"] = {"accel": 35}
    assert any("missing vel, decel" in msg for msg in _problems(d).values()), _problems(d)
    d = _simple()
    del d["cycle"][0]["descriptor"]
    task = load_task(json.dumps(d))
    first = task.cycle[0].descriptor
    assert (first.accel, first.vel, first.decel) == (100.0, 100.0, 100.0)


def test_a_task_file_that_is_not_utf8_is_named(tmp_path):
    f = tmp_path / "latin1.json"
    f.write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(TaskError, match="not UTF-8"):
        task_from_name_or_file(str(f))


def test_task_file_round_trip(tmp_path):
    task = builtin_task("pick_and_place")
    f = tmp_path / "t.json"
    f.write_text(task.model_dump_json())
    assert task_from_name_or_file(str(f)) == task
    with pytest.raises(TaskError, match="neither a built-in"):
        task_from_name_or_file(str(tmp_path / "missing.json"))


def test_via_path_requires_via_points():
    with pytest.raises(ValueError, match="via"):
        Motion(target="a", path="via")


def test_holds_carry_true_and_declared_payloads():
    holds = builtin_task("pick_and_place_6kg").holds()
    assert [h.duration_s for h in holds] == [0.2, 0.2]  # grip, release
    grip, release = holds
    assert (grip.true_payload_kg, grip.declared_payload_kg) == (6.0, 0.0)  # after the grip
    assert release.true_payload_kg == 0.0
    np.testing.assert_allclose(grip.q, builtin_task("pick_and_place_6kg").pose("pick"))
    plc = [h.duration_s for h in builtin_task("load_unload").holds()]
    # PLC waits at their mean, the floor's share included (1.0 ± 0.3 s floored at 0.2 s: +0.35 ms)
    assert any(abs(d - 1.000354) < 1e-6 for d in plc) and any(abs(d - 0.500038) < 1e-6 for d in plc)


@pytest.mark.parametrize(
    "wait",
    [
        {"mean_s": 1.0, "std_s": 0.3, "min_s": 0.2},
        {"mean_s": 0.1, "std_s": 0.3, "min_s": 0.3},
        {"mean_s": 0.1, "std_s": 0.4, "min_s": 0.0, "distribution": "uniform"},
        {"mean_s": 0.5, "std_s": 0.2, "min_s": 0.55, "distribution": "uniform"},
        {"mean_s": 0.7, "std_s": 0.0, "min_s": 0.5},
    ],
)
def test_a_plc_wait_expected_duration_is_the_mean_of_its_draws(wait):
    """E[max(min_s, X)] in closed form against the simulator's own draws (seeded)."""
    from thermopt_core.cell import CellSettings, PlcWait, SimulatedCell, builtin_task

    w = PlcWait(**wait)
    cell = SimulatedCell(builtin_task("simple"), settings=CellSettings())
    rng = np.random.default_rng(7)
    draws = np.array([cell._draw_wait(w, rng) for _ in range(200_000)])
    assert w.expected_s == pytest.approx(draws.mean(), abs=4 * draws.std() / np.sqrt(draws.size) + 1e-12)


def _carrying(mass_kg, com_m, declared=None):
    d = json.loads(json.dumps(builtin_task("pick_and_place_6kg").model_dump()))
    grip = next(s for s in d["cycle"] if s.get("kind") == "gripper" and s["action"] == "grip")
    grip.update(mass_kg=mass_kg, com_offset_m=com_m, declared_mass_kg=declared)
    return d, d["cycle"].index(grip)


def test_a_part_no_joint_can_hold_is_named_by_its_grip(rx90):
    # 50 kg: J2's static torque alone is twice its peak, so no profile exists and the plant's copper
    # losses run away; the task is refused at submission naming the grip's field, not by the solver.
    d, g = _carrying(50.0, 0.05)
    problems = _problems(d, rx90)
    assert list(problems) == [f"cycle[{g}].mass_kg"]
    message = problems[f"cycle[{g}].mass_kg"]
    assert "cannot hold 50 kg" in message and "joint_2" in message
    # the same check on an over-declared part names the declared mass instead
    d, g = _carrying(6.0, 0.05, declared=50.0)
    assert list(_problems(d, rx90)) == [f"cycle[{g}].declared_mass_kg"]
    # an under-declared one is the cell's to reveal: the planner does not know its true mass
    d, _ = _carrying(50.0, 0.05, declared=2.0)
    load_task(d).resolve(rx90)


def test_a_heavy_part_the_joints_can_hold_is_accepted(rx90):
    d, _ = _carrying(12.0, 0.05)
    load_task(d).resolve(rx90)  # the sheet's reduced-dynamics maximum
    # the check is the peak torque itself: a part just under it is accepted, just over it refused
    from thermopt_core.robot import Payload

    task = load_task(d)
    carried = [m for m in task.resolve(rx90) if m.grip_index is not None]
    lam = np.linspace(0.0, 1.0, 33)

    def worst(kg):
        robot = rx90.with_payload(Payload.point_mass(kg, 0.05))
        return max(np.max(np.abs(robot.gravity(m.path.sample(lam).q)) / rx90.peak_torque) for m in carried)

    lo, hi = 12.0, 50.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if worst(mid) <= 1.0 else (lo, mid)
    load_task(_carrying(lo * 0.999, 0.05)[0]).resolve(rx90)
    with pytest.raises(TaskError):
        load_task(_carrying(hi * 1.001, 0.05)[0]).resolve(rx90)


def _held_only(mass_kg, declared=None):
    """A part gripped, held 10 s with the arm out, released: no motion carries it (review 15)."""
    grip = {"kind": "gripper", "action": "grip", "mass_kg": mass_kg, "com_offset_m": 0.1, "duration_s": 0.2}
    if declared is not None:
        grip["declared_mass_kg"] = declared
    return {
        "name": "hold_only",
        "poses": {"out": [0.0, -1.2, -0.2, 0.0, -0.3, 0.0], "in": [0.5, -0.3, -1.5, 0.0, -0.9, 0.0]},
        "start": "out",
        "cycle": [
            grip,
            {"kind": "pause", "duration_s": 10.0},
            {"kind": "gripper", "action": "release", "duration_s": 0.2},
            {"kind": "motion", "target": "in"},
            {"kind": "motion", "target": "out"},
        ],
    }


def test_a_part_held_but_never_carried_is_checked_where_it_is_held(rx90):
    problems = _problems(_held_only(30.0), rx90)
    assert list(problems) == ["cycle[0].mass_kg"] and "(at rest)" in problems["cycle[0].mass_kg"]
    load_task(_held_only(3.0)).resolve(rx90)
