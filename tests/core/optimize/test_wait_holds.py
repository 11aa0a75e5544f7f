"""A PLC wait drawn as zero ticks (review 17): its hold is counted at the hold's own rates, learnt
from the cycles it lasted, not at the braking sample of the motion before it."""

import json

import numpy as np
import pytest

from thermopt_core.cell import CycleCommand, SimulatedCell, load_task
from thermopt_core.optimize.factor_search import UniformFactor
from thermopt_core.optimize.measured import measured_mean_squares
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.optimize.run import CellOptimisation
from thermopt_core.optimize.wait_holds import HoldRates, sample_window
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

# Review 17's task: an 8 kg part lifted arm out and held through a wait of 0.6 ± 1.2 s (normal, no
# floor: about a third of the draws are zero ticks), then lowered.
LIFT_HOLD_WAIT = """{
  "name": "lift_hold_wait",
  "poses": {"low": [0.0, -1.25, -1.05, 0.0, -0.85, 0.0], "up": [0.4, -0.35, -1.25, 0.0, -1.55, 0.0]},
  "start": "low",
  "cycle": [
    {"kind": "gripper", "action": "grip", "mass_kg": 8.0, "com_offset_m": 0.06, "duration_s": 0.1},
    {"kind": "motion", "name": "lift", "target": "up", "descriptor": {"accel": 30, "vel": 40, "decel": 30}},
    {"kind": "plc_wait", "name": "gauge", "mean_s": 0.6, "std_s": 1.2, "distribution": "normal"},
    {"kind": "motion", "name": "lower", "target": "low", "descriptor": {"accel": 30, "vel": 40, "decel": 30}},
    {"kind": "gripper", "action": "release", "duration_s": 0.1}
  ]
}"""


def _wait_ticks(m) -> int:
    (seg,) = [s for s in m.segments if s.kind == "plc_wait"]
    i0, i1 = sample_window(m.t, seg.start_s, seg.end_s)
    return i1 - i0


@pytest.fixture(scope="module")
def cycles():
    task = load_task(LIFT_HOLD_WAIT)
    thermal = default_thermal_model().with_limits(t_max_c=56.0)
    cell = SimulatedCell(task, thermal_model=thermal, seed=3)
    return task, thermal, [cell.execute(CycleCommand.nominal()) for _ in range(30)]


def test_hold_rates_learn_the_waits_samples_and_round_trip(cycles):
    task, _, ms = cycles
    rates = HoldRates(1, 6)
    assert rates.rates(0) is None
    for m in ms:
        rates.observe(m)
    held = [m for m in ms if _wait_ticks(m) > 0]
    samples = np.concatenate(
        [
            m.torque[slice(*sample_window(m.t, s.start_s, s.end_s))]
            for m in held
            for s in m.segments
            if s.kind == "plc_wait"
        ]
    )
    np.testing.assert_allclose(rates.rates(0)[0], np.mean(samples**2, axis=0), rtol=1e-12)
    again = HoldRates(1, 6)
    again.restore(rates.state())
    np.testing.assert_array_equal(again.rates(0), rates.rates(0))
    again.restore(None)  # a checkpoint from before: nothing learnt
    assert again.rates(0) is None
    none = HoldRates(0, 6)  # a task without waits, through JSON
    none.restore(json.loads(json.dumps(none.state())))
    with pytest.raises(ValueError, match="does not fit"):
        HoldRates(2, 6).restore(rates.state())


def test_a_zero_tick_wait_counts_its_hold_like_the_cycles_that_drew_one(cycles):
    """Every cycle of one command, each with its wait at the expected duration, measures the same
    mean Γ² up to noise; with the braking sample standing in, the zero-tick cycles read J2 and J3
    far lower (the review: the band 3.7 K under the truth, an answer 0.38 K over T_max)."""
    task, thermal, ms = cycles
    problem = UniformFactor(task, default_rx90(), thermal, confidence=0.0)
    zero = [k for k, m in enumerate(ms) if _wait_ticks(m) == 0]
    held = [k for k, m in enumerate(ms) if _wait_ticks(m) > 0]
    assert len(zero) >= 5 and len(held) >= 10  # (seeded: a third of the draws are zero)
    means = problem._wait_means_s
    i2_held = np.array([measured_mean_squares(ms[k], means)[0] for k in held])
    centre, spread = i2_held.mean(axis=0), i2_held.std(axis=0)
    # Before any cycle held: the planner's gravity at the pose with the part.
    first_zero = measured_mean_squares(ms[zero[0]], means, problem.wait_stand_ins())[0]
    for m in ms:
        problem.hold_rates.observe(m)
    learnt = np.array([measured_mean_squares(ms[k], means, problem.wait_stand_ins())[0] for k in zero])
    braking = np.array([measured_mean_squares(ms[k], means)[0] for k in zero])
    for j in (1, 2):  # J2 and J3 hold the part against gravity
        assert np.all(np.abs(learnt[:, j] - centre[j]) <= 4 * spread[j] + 1e-3 * centre[j])
        assert abs(first_zero[j] - centre[j]) <= 0.02 * centre[j]
        assert np.all(braking[:, j] < centre[j] - 10 * spread[j])  # the defect this replaces


def test_the_optimisation_learns_the_holds_and_checkpoints_them(cycles):
    task, thermal, _ = cycles
    problem = UniformFactor(task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=3)
    run = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=6))
    for _ in range(6):
        run.step()
    assert problem.hold_rates.rates(0) is not None
    state = run.checkpoint()["hold_rates"]
    resumed = CellOptimisation.resume(
        SimulatedCell(task, thermal_model=thermal, seed=3),
        UniformFactor(task, default_rx90(), thermal),
        run.checkpoint(),
    )
    np.testing.assert_array_equal(resumed.problem.hold_rates.rates(0), problem.hold_rates.rates(0))
    assert state["counts"][0] > 0


# Review 17b: a 15 kg part declared 1 kg, held only through a wait of 1.0 ± 2.5 s (34 % zero draws),
# with J5 carrying it; cell seed 16 draws the wait as zero ticks in all four nominal repeats.
WAIT_ONLY_PART = {
    "name": "underdeclared_wait_only_wrist",
    "poses": {"low": [0.0, -1.25, -1.05, 0.0, 0.0, 0.0], "up": [0.4, -0.35, -1.25, 0.0, 0.0, 0.0]},
    "start": "low",
    "cycle": [
        {
            "kind": "motion",
            "name": "lift",
            "target": "up",
            "descriptor": {"accel": 30, "vel": 40, "decel": 30},
        },
        {
            "kind": "gripper",
            "action": "grip",
            "mass_kg": 15.0,
            "declared_mass_kg": 1.0,
            "com_offset_m": 0.06,
            "duration_s": 0.0,
        },
        {"kind": "plc_wait", "name": "held", "mean_s": 1.0, "std_s": 2.5, "distribution": "normal"},
        {"kind": "gripper", "action": "release", "duration_s": 0.0},
        {
            "kind": "motion",
            "name": "lower",
            "target": "low",
            "descriptor": {"accel": 30, "vel": 40, "decel": 30},
        },
    ],
}


def test_nominal_repeats_whose_wait_drew_zero_are_judged_again_once_the_hold_is_measured():
    """Review 17b: with every nominal repeat drawing the wait as zero ticks, the part (carried only
    there) was never measured, the repeats counted it at its declared 1 kg, and the uniform answer
    (the task's own settings) stabilised 0.57 K over T_max under a band 23.6 K below the truth. The
    nominal now repeats until the wait lasts a tick, and its earlier repeats are judged again."""
    task = load_task(json.dumps(WAIT_ONLY_PART))
    thermal = default_thermal_model().with_limits(t_max_c=70.0)
    cell = SimulatedCell(task, thermal_model=thermal, seed=16)
    problem = UniformFactor(task, default_rx90(), thermal)
    run = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=16))
    res = run.run()
    nominal = [r for r in run.reports if r.phase == "nominal"]
    assert len(nominal) > 4  # extended: the first four drew zero ticks
    group = np.asarray(run.noise.groups[run.nominal_key])
    j5 = thermal.point_names.index("J5 motor") if "J5 motor" in thermal.point_names else 4
    assert np.ptp(group[:, j5]) < 0.05  # one hold for every repeat (it was 0.5 of the budget apart)
    assert res.best_cycle is not None
    truth = np.asarray(res.true_stabilized_temperature_c)
    assert np.all(truth <= thermal.t_max_c)
    assert np.all(np.asarray(res.predicted_upper_c) >= truth - 0.05)
