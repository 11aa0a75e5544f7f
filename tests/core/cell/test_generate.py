"""The seeded task generator: deterministic, valid, feasible at the nominal, varied."""

import json
from collections import Counter

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, CycleCommand, SimulatedCell, load_task
from thermopt_core.cell.generate import GeneratedCase, _scaled, generate_case, generate_cases, generate_task
from thermopt_core.cell.task import Gripper, Pause, PlcWait
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

FAST_SEEDS = (0, 1, 5, 11)


@pytest.fixture(scope="module")
def cases() -> dict[int, GeneratedCase]:
    return {s: generate_case(s) for s in FAST_SEEDS}


def test_same_seed_same_task_other_seed_other_task(cases):
    again = generate_case(FAST_SEEDS[0])
    assert again.to_json() == cases[FAST_SEEDS[0]].to_json()
    assert again.t_max_c == cases[FAST_SEEDS[0]].t_max_c and again.bound == cases[FAST_SEEDS[0]].bound
    assert len({c.to_json() for c in cases.values()}) == len(cases)
    assert generate_task(FAST_SEEDS[1]) == cases[FAST_SEEDS[1]].task


def test_json_round_trip_is_the_same_task(cases, tmp_path):
    for case in cases.values():
        path = tmp_path / f"{case.task.name}.json"
        path.write_text(case.to_json())
        assert load_task(path.read_text()) == case.task
        json.dumps(case.to_dict())


def test_poses_and_paths_inside_the_ranges_with_room(cases):
    robot = default_rx90()
    span = robot.upper - robot.lower
    for case in cases.values():
        for m in case.task.resolve(robot):
            lo, hi = m.path.joint_extrema()
            assert np.all(lo >= robot.lower + 0.05 * span) and np.all(hi <= robot.upper - 0.05 * span)
        for name, q in case.task.poses.items():
            if not name.startswith("v"):  # stations, not via points: away from the wrist singularity
                assert abs(q[4]) >= 0.29, (case.seed, name)


@pytest.mark.parametrize("seed", FAST_SEEDS)
def test_nominal_cycle_runs_within_every_limit_on_a_noisy_cell(cases, seed):
    case = cases[seed]
    robot = default_rx90()
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    cell = SimulatedCell(case.task, thermal_model=thermal, seed=1000 + seed)
    for _ in range(3):
        m = cell.execute()
        assert m.events == ()
        assert np.all(m.truth.stabilised_c <= case.t_max_c)
        assert np.all(thermal.predict_cycle(m.t, m.torque, m.qd) <= case.t_max_c)
        # measured velocities: the true ones plus σ = 0.002 rad/s noise
        assert np.all(np.abs(m.qd) <= robot.velocity_limit + 0.01)


def test_a_thermal_case_binds_before_the_torques(cases):
    thermal_cases = [c for c in cases.values() if c.bound == "thermal"]
    assert thermal_cases
    for case in thermal_cases:
        # Independently: the fastest uniform derating the torques allow runs over T_max in truth.
        cell = SimulatedCell(case.task, settings=CellSettings(noise=False, plc_jitter=False))
        f = case.nominal.fast_factor
        m = cell.execute(
            CycleCommand.bang_zero_bang([_scaled(mo.descriptor, f) for _, mo in case.task.motions])
        )
        assert m.events == ()
        assert np.max(m.truth.stabilised_c) > case.t_max_c - 0.5
        assert case.nominal.max_temperature_c <= case.t_max_c - 2.0


def test_a_hot_nominal_case_runs_over_its_t_max_and_a_slowed_cycle_inside():
    """hot_nominal: T_max below the task's own cycle (the optimisers must slow it), checked
    independently on a noise-free cell: the nominal over T_max in truth or by the model, the
    cycle at half the descriptors inside by the margin."""
    case = generate_case(903, bound="thermal", hot_nominal=True)
    assert case.bound == "thermal" and case.variants["hot_nominal"] is True
    assert case.nominal.max_temperature_c >= case.t_max_c + 2.0
    cell = SimulatedCell(case.task, settings=CellSettings(noise=False, plc_jitter=False))
    thermal = default_thermal_model()
    for factor, over in ((1.0, True), (0.5, False)):
        m = cell.execute(
            CycleCommand.bang_zero_bang([_scaled(mo.descriptor, factor) for _, mo in case.task.motions])
        )
        hottest = max(np.max(m.truth.stabilised_c), np.max(thermal.predict_cycle(m.t, m.torque, m.qd)))
        assert bool(hottest > case.t_max_c) is over
        if not over:
            assert hottest <= case.t_max_c - 2.0
    # The option draws nothing: the default sets are unchanged.
    assert generate_case(903, bound="thermal").to_json() != case.to_json()
    assert generate_case(3, bound="thermal").to_json() == generate_case(3, bound="thermal").to_json()


def test_forced_bound_and_bad_options():
    assert generate_case(3, bound="thermal").bound == "thermal"
    assert generate_case(3, bound="torque").bound in ("torque", "hardware")
    with pytest.raises(ValueError, match="options"):
        generate_case(0, colour="red")
    with pytest.raises(ValueError, match="min_motions"):
        generate_case(0, min_motions=1)
    small = generate_case(4, max_motions=3)
    assert 2 <= len(small.task.motions) <= 3


@pytest.mark.slow
def test_fifty_seeds_cover_every_variant():
    cases = generate_cases(50)
    bounds = Counter(c.bound for c in cases)
    assert bounds["thermal"] >= 8 and bounds["torque"] + bounds["hardware"] >= 8, bounds
    assert bounds["torque"] >= 5, bounds
    n_motions = [len(c.task.motions) for c in cases]
    assert min(n_motions) <= 3 and max(n_motions) >= 11
    assert all(2 <= n <= 12 for n in n_motions)
    paths = Counter(m.path for c in cases for _, m in c.task.motions)
    assert paths["via"] >= 20 and paths["joint"] >= 20
    grips = [s for c in cases for s in c.task.cycle if isinstance(s, Gripper) and s.action == "grip"]
    declared = Counter(
        "declared" if g.declared_mass_kg is None else ("under" if g.declared_mass_kg < g.mass_kg else "over")
        for g in grips
    )
    assert min(declared.values()) >= 5 and len(declared) == 3, declared
    assert any(sum(isinstance(s, Gripper) and s.action == "grip" for s in c.task.cycle) >= 3 for c in cases)
    waits = Counter(s.distribution for c in cases for s in c.task.cycle if isinstance(s, PlcWait))
    assert waits["normal"] >= 5 and waits["uniform"] >= 5
    assert sum(isinstance(s, Pause) for c in cases for s in c.task.cycle) >= 10
    assert len({c.t_max_c for c in cases if c.bound == "thermal"}) >= 5  # T_max per task, not one value


def test_module_command_writes_a_task_the_cli_reads(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "gen5.json"
    r = subprocess.run(
        [sys.executable, "-m", "thermopt_core.cell.generate", "--seed", "5", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    case = generate_case(5)
    assert load_task(out.read_text()) == case.task
    assert f"--t-max {case.t_max_c:g}" in r.stderr
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "thermopt_core.cli",
            "simulate",
            "--task",
            str(out),
            "--t-max",
            f"{case.t_max_c:g}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "!" not in r.stdout  # no event, nothing above T_max at the nominal
