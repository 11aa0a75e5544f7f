"""The global optimiser on the simulated cell: it sees only measurements."""

import json

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.cell.protocol import MAX_LIMIT_MARGIN
from thermopt_core.optimize.export import export_descriptors, export_trajectory_csv
from thermopt_core.optimize.measured import measured_constraints
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import CellOptimisation, OptimisationConfig
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


@pytest.fixture(scope="module")
def thermal():
    return default_thermal_model()


def _run(task_name, problem_cls, thermal, cycles, seed=1, **cfg):
    task = builtin_task(task_name)
    problem = problem_cls(task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=seed)
    opt = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=cycles, **cfg))
    return opt, opt.run()


def test_bzb_tuning_shortens_simple_and_stays_cool(thermal):
    opt, res = _run("simple", BangZeroBangTuning, thermal, 60)
    assert res.optimized_cycle_time_s < 0.8 * res.nominal_cycle_time_s
    assert np.all(np.asarray(res.true_stabilized_temperature_c) <= np.asarray(res.t_max_c) + 0.5)
    # the best point was measured feasible, and the tuned descriptors respect the hardware bounds
    lo, hi = opt.problem.bounds()
    assert np.all(np.asarray(res.x_best) >= lo) and np.all(np.asarray(res.x_best) <= hi)
    assert res.cycles == 60 and "budget" in res.stop_reason


@pytest.mark.slow
@pytest.mark.parametrize("problem_cls", [BangZeroBangTuning, TwoLevelResources])
def test_both_problems_shorten_pick_and_place_and_stay_cool(thermal, problem_cls):
    opt, res = _run("pick_and_place", problem_cls, thermal, 30)
    assert res.optimized_cycle_time_s < 0.5 * res.nominal_cycle_time_s
    assert np.all(np.asarray(res.true_stabilized_temperature_c) <= np.asarray(res.t_max_c) + 0.5)
    # No limit event; a cycle may measure a hair over a limit it sits at (within its noise
    # allowance: sensor noise), and rarely more than that (the first start, learnt far away).
    assert res.limit_events == 0 and res.violations <= 4
    beyond_noise = [
        r.cycle
        for r in opt.reports
        if np.any(np.asarray(r.constraints) > np.asarray(r.noise_allowance or np.zeros(len(r.constraints))))
    ]
    assert len(beyond_noise) <= 2, beyond_noise


def test_every_cycle_is_reported(thermal):
    opt, res = _run("simple", BangZeroBangTuning, thermal, 12)
    assert len(opt.reports) == 12
    r = opt.reports[5].to_dict()
    for key in (
        "x",
        "cycle_time_s",
        "predicted_temperature_c",
        "constraints",
        "penalty_state",
        "true_temperature_c",
        "true_stabilized_temperature_c",
        "screened",
    ):
        assert key in r
    json.dumps(r)  # serialisable for the event log


def test_safety_screen_keeps_executed_cycles_cooler(thermal):
    _, screened = _run("simple", BangZeroBangTuning, thermal, 40, model_start=False)
    _, raw = _run("simple", BangZeroBangTuning, thermal, 40, model_start=False, safety_screen=False)
    assert screened.violations < raw.violations
    assert raw.screened == 0 and screened.screened > 0


@pytest.mark.parametrize("stop_at", [2, 5, 30])  # in the nominal repeats, the start's refinement, NEWUOA
def test_resumed_run_continues_bit_identically(thermal, stop_at):
    task = builtin_task("simple")

    def make():
        return SimulatedCell(task, thermal_model=thermal, seed=4), BangZeroBangTuning(
            task, default_rx90(), thermal
        )

    cell, problem = make()
    a = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=80))
    for _ in range(stop_at):
        a.step()
    if stop_at == 2:
        assert a._nominal_left > 0  # the checkpoint falls within the nominal repeats
    if stop_at == 5:
        assert a._refine_left > 0  # the checkpoint falls within the refinement
    cp = json.loads(json.dumps(a.checkpoint()))
    after_a = [a.step() for _ in range(15)]
    cell_b, problem_b = make()
    b = CellOptimisation.resume(cell_b, problem_b, cp)
    after_b = [b.step() for _ in range(15)]
    a.cancel()
    b.cancel()
    for ra, rb in zip(after_a, after_b, strict=True):
        assert ra.x == rb.x and ra.cycle_time_s == rb.cycle_time_s and ra.cycle == rb.cycle
        assert ra.true_temperature_c == rb.true_temperature_c and ra.constraints == rb.constraints
    assert a.problem.noise_allowance().tolist() == b.problem.noise_allowance().tolist()


def test_cancel_stops_between_cycles(thermal):
    task = builtin_task("simple")
    opt = CellOptimisation(
        SimulatedCell(task, thermal_model=thermal), BangZeroBangTuning(task, default_rx90(), thermal)
    )
    for _ in range(5):
        opt.step()
    opt.cancel()
    assert opt.step() is None and opt.result().stop_reason == "cancelled"


@pytest.mark.slow
def test_two_level_shortens_simple_and_beats_bzb(thermal):
    _, bzb = _run("simple", BangZeroBangTuning, thermal, 80)
    _, two = _run("simple", TwoLevelResources, thermal, 80)
    assert two.optimized_cycle_time_s < bzb.optimized_cycle_time_s
    assert np.all(np.asarray(two.true_stabilized_temperature_c) <= np.asarray(two.t_max_c) + 0.5)


def test_export_has_descriptors_and_trajectories(thermal):
    opt, res = _run("simple", BangZeroBangTuning, thermal, 8)
    rows = export_descriptors(opt.problem, res)
    assert len(rows) == 2 and {"accel_pct", "vel_pct", "decel_pct", "duration_s"} <= set(rows[0])
    csv_text = export_trajectory_csv(opt.problem, res)
    header = csv_text.splitlines()[0].split(",")
    assert header[:2] == ["motion", "t_s"] and len(header) == 2 + 18


def test_measured_constraint_is_eq_7_normalised(thermal):
    task = builtin_task("simple")
    m = SimulatedCell(task, thermal_model=thermal).execute()
    c, temperature = measured_constraints(thermal, m)
    residual = thermal.constraint(m.t, m.torque, m.qd)
    np.testing.assert_allclose(c, residual / (thermal.budget_rate * m.cycle_time_s), rtol=1e-10)


def test_measured_constraint_counts_each_plc_wait_at_its_mean(thermal):
    """The jittered cycles of a noiseless cell measure the mean cycle's constraint: the same as
    a cell whose waits all last their mean (whole ticks here), and nothing like cycle to cycle."""
    from thermopt_core.cell import CellSettings

    task = builtin_task("load_unload")
    waits = [w for w in task.cycle if w.kind == "plc_wait"]
    assert waits and all(w.std_s > 0 for w in waits)
    problem = BangZeroBangTuning(task, default_rx90(), thermal)
    means = [max(w.mean_s, w.min_s) for w in waits]
    assert all(abs(m / 0.004 - round(m / 0.004)) < 1e-9 for m in means)  # whole controller ticks
    cmd = problem.command(problem.nominal() * 2)
    fixed = SimulatedCell(task, thermal_model=thermal, settings=CellSettings(noise=False, plc_jitter=False))
    reference = problem.measured(fixed.execute(cmd), cmd)[0]
    jittered = SimulatedCell(task, thermal_model=thermal, settings=CellSettings(noise=False), seed=3)
    raw, mean_cycle, times = [], [], []
    for _ in range(6):
        m = jittered.execute(cmd)
        times.append(m.cycle_time_s)
        raw.append(measured_constraints(thermal, m)[0])
        mean_cycle.append(problem.measured(m, cmd)[0])
    assert np.ptp(times) > 0.1  # the waits did vary
    np.testing.assert_allclose(np.array(mean_cycle), np.tile(reference, (6, 1)), atol=1e-9)
    assert np.ptp(np.array(raw)[:, 0]) > 1e-3  # what a single cycle's eq. (7) would have said


def _cycles_to_reach(reports, target_s):
    """The first cycle whose best feasible cycle time is within ``target_s``."""
    for r in reports:
        if r.best_cycle_time_s is not None and r.best_cycle_time_s <= target_s:
            return r.cycle
    return len(reports)


@pytest.mark.slow
def test_warm_start_after_a_payload_change_converges_faster(thermal):
    """The report's method (no model-based start): a warm start from the unloaded optimum
    reaches the loaded optimum in fewer cycles than a cold start from the nominal."""
    robot = default_rx90()
    light = builtin_task("pick_and_place")
    heavy = builtin_task("pick_and_place_6kg")
    cfg = OptimisationConfig(max_cycles=80, model_start=False)
    first = CellOptimisation(
        SimulatedCell(light, thermal_model=thermal, seed=1), BangZeroBangTuning(light, robot, thermal), cfg
    )
    first_res = first.run()
    cold = CellOptimisation(
        SimulatedCell(heavy, thermal_model=thermal, seed=2), BangZeroBangTuning(heavy, robot, thermal), cfg
    )
    cold_res = cold.run()
    warm = CellOptimisation(
        SimulatedCell(heavy, thermal_model=thermal, seed=2),
        BangZeroBangTuning(heavy, robot, thermal),
        cfg,
        x0=np.asarray(first_res.x_best),
    )
    warm_res = warm.run()
    target = 1.01 * min(cold_res.optimized_cycle_time_s, warm_res.optimized_cycle_time_s)
    assert _cycles_to_reach(warm.reports, target) < _cycles_to_reach(cold.reports, target)


@pytest.mark.slow
def test_modifier_adapted_start_finds_the_loaded_optimum_in_a_few_cycles(thermal):
    """Default method: the model corrected by what each start cycle measured is re-solved, so
    the undeclared 6 kg part is learnt in a few cycles, cold or warm, with no cycle over."""
    robot = default_rx90()
    light = builtin_task("pick_and_place")
    heavy = builtin_task("pick_and_place_6kg")
    cfg = OptimisationConfig(max_cycles=12)
    first_res = CellOptimisation(
        SimulatedCell(light, thermal_model=thermal, seed=1), BangZeroBangTuning(light, robot, thermal), cfg
    ).run()
    reference = CellOptimisation(
        SimulatedCell(heavy, thermal_model=thermal, seed=2),
        BangZeroBangTuning(heavy, robot, thermal),
        OptimisationConfig(max_cycles=80, model_start=False),
        x0=np.asarray(first_res.x_best),
    ).run()
    for x0 in (None, np.asarray(first_res.x_best)):
        opt = CellOptimisation(
            SimulatedCell(heavy, thermal_model=thermal, seed=2),
            BangZeroBangTuning(heavy, robot, thermal),
            cfg,
            x0=x0,
        )
        res = opt.run()
        # At most one limit event per motion (the rule) and a noisy over or two.
        assert res.limit_events <= len(opt.problem.motions) and res.violations <= 2
        # Faster than the reference method's warm start after 80 cycles, within 4 cycles of the
        # nominal repeats (the noise allowances come from them).
        assert _cycles_to_reach(opt.reports, reference.optimized_cycle_time_s) <= cfg.noise_repeats + 4
        refine = [e for e in opt.log if e.get("refine")]
        assert 2 <= len(refine) <= 1 + cfg.start_refinements


def test_two_level_splines_keep_free_what_the_nominal_showed_the_model_misses(thermal):
    """The planner's friction is low for the real arm and the 6 kg part is declared as nothing:
    the nominal repeats identify the part from the measured torques (6 kg within 0.05), and each
    motion's spline keeps free the share of its limits the measured factor says the model still
    misses (the friction: a few %). With the declared part the fastest splines overload the real
    arm; with the identified part and the learnt margins they do not."""
    from thermopt_core.cell import CellSettings

    task = builtin_task("pick_and_place_6kg")
    problem = TwoLevelResources(task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=3)
    opt = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    tight = problem.command(problem.bounds()[1])
    quiet = CellSettings(noise=False)
    overload = SimulatedCell(task, thermal_model=thermal, settings=quiet).execute(tight).events
    assert any("torque above its peak" in e for e in overload)
    for _ in range(opt.config.noise_repeats):
        opt.step()
    (grip,) = [i for i, s in enumerate(task.cycle) if getattr(s, "action", None) == "grip"]
    assert abs(problem.part_masses[grip] - task.cycle[grip].mass_kg) < 0.05
    (part,) = opt.payloads.parts()
    assert part.adopted and part.declared_kg == 0.0 and part.sigma_kg < 0.05
    margins = problem.limit_margins
    k = opt.modifier.scale[problem.torque_slice]
    assert 1.0 < k.max() < 1.1 and np.all(margins >= 1e-3)
    # (1 − margin)·k ≤ 1 − 2·allowance on both limits: the allowance is re-estimated as repeats
    # come, and a limit-bound spline must stay inside the screen's judgement of it.
    # k: the larger of the motion's factor and its joints' (a joint the model under-predicts
    # more than the binding one may bind at the faster splines).
    a, kk = 2 * problem.noise_allowance(), opt.modifier.effective_scale()
    assert np.all(kk >= opt.modifier.scale - 1e-12)
    need = np.maximum(
        1 - (1 - a[problem.torque_slice]) / kk[problem.torque_slice],
        1 - (1 - a[problem.velocity_slice]) / kk[problem.velocity_slice],
    )
    np.testing.assert_allclose(margins, np.clip(need, 1e-3, MAX_LIMIT_MARGIN), atol=1e-6)
    # The carrying motions' commands tell the controller the identified part, and the fastest
    # splines now stay inside the real arm's limits.
    fast = problem.command(problem.bounds()[1])
    carrying = [k for k, m in enumerate(problem.motions) if m.grip_index == grip]
    assert carrying and all(fast.motions[k].payload_kg == problem.part_masses[grip] for k in carrying)
    assert not SimulatedCell(task, thermal_model=thermal, settings=quiet).execute(fast).events


def test_peak_torque_constraints_are_per_motion_and_measured_in_each_window(thermal):
    """One constraint per motion: the model's and the measurement's agree motion by motion on a
    noiseless cell with the planner's own robot, and each reads only its motion's samples."""
    from thermopt_core.cell import CellSettings
    from thermopt_core.optimize.measured import motion_peak_torques

    task = builtin_task("pick_and_place")
    robot = default_rx90()
    problem = BangZeroBangTuning(task, robot, thermal)
    names = problem.constraint_names
    tq = problem.torque_slice
    assert names[tq] == [f"peak_torque:{m.label}" for m in problem.motions]
    assert names[problem.velocity_slice] == [f"velocity:{m.label}" for m in problem.motions]
    x = problem.nominal() * 2.5
    cell = SimulatedCell(
        task, planner_robot=robot, true_robot=robot, thermal_model=thermal, settings=CellSettings(noise=False)
    )
    m = cell.execute(problem.command(x))
    measured = problem.measured(m, problem.command(x))[0][tq]
    predicted = problem.predict(x).constraints[tq]
    # Sample by sample, as the controller checks its limits: a noiseless cell reads the prediction.
    np.testing.assert_allclose(measured, predicted, atol=1e-6)
    raw = [
        np.max(np.abs(m.torque[round(s.start_s / 0.004) : round(s.end_s / 0.004)]) / robot.peak_torque)
        for s in m.segments
        if s.kind == "motion"
    ]
    np.testing.assert_allclose(np.array(raw) - 1, predicted, atol=1e-6)  # the windows are the motions'
    assert np.all(measured >= predicted - 0.1)
    # A spike inside one motion's window shows in that motion's constraint only.
    k = 2
    seg = next(s for s in m.segments if s.motion_index == k)
    i = int(round(0.5 * (seg.start_s + seg.end_s) / 0.004))
    spiked = m.torque.copy()
    spiked[i - 3 : i + 4, 1] = 10 * robot.peak_torque[1]
    from dataclasses import replace

    before = motion_peak_torques(m, robot.peak_torque, len(problem.motions))
    after = motion_peak_torques(replace(m, torque=spiked), robot.peak_torque, len(problem.motions))
    assert after[k] > 5 and np.array_equal(np.delete(after, k), np.delete(before, k))
    # The ticks after a motion (the next segment's) are not the motion's; its last tick is;
    # and the sample at t_c is the next cycle's first, not a neighbour of t = 0.
    i_end = int(round(seg.end_s / 0.004))
    spiked = m.torque.copy()
    spiked[i_end - 1, 1] = 10 * robot.peak_torque[1]
    after = motion_peak_torques(replace(m, torque=spiked), robot.peak_torque, len(problem.motions))
    assert after[k] > 5
    spiked[i_end - 1, 1] = m.torque[i_end - 1, 1]
    spiked[i_end + 1, 1] = 10 * robot.peak_torque[1]
    after = motion_peak_torques(replace(m, torque=spiked), robot.peak_torque, len(problem.motions))
    assert after[k] == before[k]
    spiked = m.torque.copy()
    spiked[-1, :] = 10 * robot.peak_torque
    after = motion_peak_torques(replace(m, torque=spiked), robot.peak_torque, len(problem.motions))
    np.testing.assert_array_equal(after, before)


def test_a_measurement_without_segments_falls_back_to_the_whole_cycle(thermal):
    """An external cell that does not time its segments: each motion answers for the cycle's
    peak torque and the PLC waits count as measured."""
    from dataclasses import replace

    from thermopt_core.optimize.measured import motion_peak_torques

    task = builtin_task("load_unload")
    problem = BangZeroBangTuning(task, default_rx90(), thermal)
    m = SimulatedCell(task, thermal_model=thermal, seed=1).execute(problem.command(problem.nominal()))
    bare = replace(m, segments=())
    n = len(problem.motions)
    per_motion = motion_peak_torques(m, problem.planner.robot.peak_torque, n)
    whole = motion_peak_torques(bare, problem.planner.robot.peak_torque, n)
    np.testing.assert_allclose(whole, np.full(n, per_motion.max()))
    raw = measured_constraints(thermal, m, confidence=problem.confidence)[0]
    np.testing.assert_array_equal(
        problem.measured(bare, problem.command(problem.nominal()))[0][: raw.size], raw
    )


@pytest.mark.slow
def test_bzb_from_a_limit_bound_start_does_not_crawl_back_to_the_uniform_answer():
    """Generated task 19 (thermally bound): the model-based start rides the J1 thermal bound with
    most speeds at their 100 %; NEWUOA's first steps, shrunk to the room left, measured the same
    as the start for 45 cycles and the uniform answer stood (+0.0 %). With full-size first steps
    bzb keeps its own point, under the uniform answer. (Since the uniform baseline reaches past
    its first full-speed motion, this seed's run no longer stalls with the old design either:
    `test_a_start_on_the_bounds_gets_a_full_size_first_design` is the design's own test.)"""
    from thermopt_core.cell.generate import generate_case
    from thermopt_core.optimize.pipeline import make_optimisation, make_problem

    case = generate_case(19, max_motions=12)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    problem = make_problem("bzb", case.task, default_rx90(), thermal)
    cell = SimulatedCell(case.task, thermal_model=thermal, seed=0)
    res = make_optimisation("bzb", cell, problem, OptimisationConfig(max_cycles=60)).run()
    assert res.answer_source == "bzb", res.stop_reason
    assert res.optimized_cycle_time_s < 0.995 * res.uniform_cycle_time_s
