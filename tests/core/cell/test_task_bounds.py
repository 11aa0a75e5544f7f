"""Bounds at submission: what would explode sample counts, absurd waits, non-numbers, bad names."""

from __future__ import annotations

import json

import pytest

from thermopt_core.cell import TaskError, builtin_task, load_task
from thermopt_core.errors import ThermoptError


def _simple() -> dict:
    return json.loads(json.dumps(builtin_task("simple").model_dump()))


def _fields(data) -> list[str]:
    with pytest.raises(TaskError) as err:
        load_task(data)
    return [f for f, _ in err.value.problems]


@pytest.mark.parametrize("value", [0.001, 1e-300, 0.5, 0.0])
@pytest.mark.parametrize("key", ["accel", "vel", "decel"])
def test_descriptor_below_one_percent_is_refused(key, value):
    d = _simple()
    d["cycle"][0]["descriptor"] = {key: value}
    assert _fields(d) == [f"cycle[0].descriptor.{key}"]


def test_one_percent_descriptor_is_accepted():
    d = _simple()
    d["cycle"][0]["descriptor"] = {"accel": 1, "vel": 1.0, "decel": 1}
    load_task(d)


@pytest.mark.parametrize("value", [True, False, "4", None, [1.0]])
def test_a_boolean_or_string_is_not_a_number(value):
    d = _simple()
    d["cycle"].insert(0, {"kind": "gripper", "action": "grip", "mass_kg": value})
    assert _fields(d) == ["cycle[0].mass_kg"]


def test_a_boolean_joint_value_is_refused():
    d = _simple()
    d["start"] = [0.0, 0.0, 0.0, 0.0, 0.0, True]
    assert _fields(d) == ["start[5]"]


def test_integers_are_numbers():
    d = _simple()
    d["cycle"].insert(0, {"kind": "pause", "duration_s": 2})
    assert load_task(d).cycle[0].duration_s == 2.0


@pytest.mark.parametrize("mean", [1e308, 601.0, 1e6])
def test_absurd_plc_wait_means_are_refused(mean):
    d = _simple()
    d["cycle"].insert(1, {"kind": "plc_wait", "mean_s": mean})
    assert _fields(d) == ["cycle[1].mean_s"]


def test_the_holds_of_one_cycle_are_bounded_together():
    d = _simple()
    for _ in range(4):
        d["cycle"].insert(1, {"kind": "plc_wait", "mean_s": 400.0, "std_s": 10.0})
    fields = _fields(d)
    assert fields == ["cycle"]


def test_names_without_control_characters():
    d = _simple()
    d["name"] = "a\x00b"
    assert _fields(d) == ["name"]
    d = _simple()
    d["cycle"][0]["name"] = "out\x00"
    assert _fields(d) == ["cycle[0].name"]


def test_description_size_is_bounded():
    d = _simple()
    d["description"] = "x" * 10_000_000
    assert _fields(d) == ["description"]


def test_cycle_length_is_bounded():
    d = _simple()
    d["cycle"] = d["cycle"] * 101
    assert "cycle" in _fields(d)


def test_task_error_is_a_thermopt_error_and_a_value_error():
    with pytest.raises(ThermoptError):
        load_task({"name": ""})
    with pytest.raises(ValueError):
        load_task({"name": ""})


def test_a_key_given_twice_is_refused_not_silently_overwritten():
    text = json.dumps(_simple())
    twice = text.replace('"name": "simple"', '"name": "simple", "name": "other"', 1)
    assert twice != text
    with pytest.raises(TaskError, match="'name' appears twice"):
        load_task(twice)


def test_a_second_grip_before_a_release_is_refused():
    d = _simple()
    grip = {"kind": "gripper", "action": "grip", "mass_kg": 1.0}
    release = {"kind": "gripper", "action": "release"}
    d["cycle"] = [grip, d["cycle"][0], dict(grip), *d["cycle"][1:], release]
    assert _fields(d) == ["cycle[2]"]


def test_a_release_with_nothing_held_is_refused():
    d = _simple()
    d["cycle"] = [{"kind": "gripper", "action": "release"}, *d["cycle"]]
    assert _fields(d) == ["cycle[0]"]
    with pytest.raises(TaskError, match="no part held"):
        load_task(d)


def test_a_part_still_held_when_the_cycle_closes_is_refused():
    """Each cycle starts empty-handed, so a grip never released would carry its part unmodelled."""
    d = _simple()
    d["cycle"] = [*d["cycle"][:1], {"kind": "gripper", "action": "grip", "mass_kg": 2.0}, *d["cycle"][1:]]
    assert _fields(d) == ["cycle[1]"]
    with pytest.raises(TaskError, match="still held at the end of the cycle"):
        load_task(d)
    d["cycle"].append({"kind": "gripper", "action": "release"})
    load_task(d)


@pytest.mark.parametrize(
    "wait, refused",
    [
        ({"mean_s": 1.0, "std_s": 0.2, "min_s": 3.0}, True),  # every draw below the floor
        ({"mean_s": 0.5, "std_s": 0.0, "min_s": 0.7}, True),
        ({"mean_s": 0.5, "std_s": 0.2, "min_s": 0.7, "distribution": "uniform"}, True),
        ({"mean_s": 0.1, "std_s": 0.3, "min_s": 0.3}, False),  # the floor cuts into the draws
        ({"mean_s": 0.5, "std_s": 0.2, "min_s": 0.55, "distribution": "uniform"}, False),
    ],
)
def test_a_plc_floor_above_every_draw_is_refused(wait, refused):
    d = _simple()
    d["cycle"].append({"kind": "plc_wait", **wait})
    if refused:
        assert _fields(d) == [f"cycle[{len(d['cycle']) - 1}]"]
        with pytest.raises(TaskError, match="min_s .* above every draw"):
            load_task(d)
    else:
        load_task(d)


def test_an_empty_pose_name_is_named_as_a_name():
    d = _simple()
    d["poses"][""] = d["poses"][next(iter(d["poses"]))]
    with pytest.raises(TaskError, match=r'poses\[""\] \(the name\)'):
        load_task(d)


@pytest.mark.parametrize("extra", [{"mass_kg": 2.0}, {"declared_mass_kg": 1.0}])
def test_a_release_with_a_mass_is_refused(extra):
    d = _simple()
    d["cycle"] += [
        {"kind": "gripper", "action": "grip", "mass_kg": 1.0},
        {"kind": "gripper", "action": "release", **extra},
    ]
    (field,) = _fields(d)
    assert field.startswith(f"cycle[{len(d['cycle']) - 1}]")
    # a release as dumped by the model itself (mass 0, no declaration) round-trips
    d["cycle"][-1] = {"kind": "gripper", "action": "release", "mass_kg": 0.0, "declared_mass_kg": None}
    load_task(d)
