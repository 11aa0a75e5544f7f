"""The integrator's baseline (``--method uniform``) and the pipeline that runs it before a method."""

import json
import math

import numpy as np
import pytest

from thermopt_core.cell import CellSettings, SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.factor_search import UniformFactor
from thermopt_core.optimize.pipeline import TaskOptimisation, make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig, OptimisationStatus
from thermopt_core.optimize.run import CellOptimisation
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def _setup(task, method="uniform", t_max=80.0, seed=1, settings=None, confidence=0.95):
    thermal = default_thermal_model().with_limits(t_max_c=t_max)
    problem = make_problem(method, task, default_rx90(), thermal, confidence=confidence)
    return SimulatedCell(task, thermal_model=thermal, seed=seed, settings=settings), problem


def _rerun(task, problem, command, t_max, cycles=8, seed=77):
    """The answer on a fresh cell with another seed: its measured constraints, events, truths."""
    cell, _ = _setup(task, t_max=t_max, seed=seed)
    out = []
    for _ in range(cycles):
        m = cell.execute(command)
        c, _ = problem.measured(m, command)
        out.append((c, m.events, m.truth.stabilised_c))
    return out


def test_the_factor_scales_every_descriptor_within_the_hardware_bounds():
    task = builtin_task("pick_and_place")
    _, problem = _setup(task)
    bzb = make_problem("bzb", task, default_rx90(), default_thermal_model())
    nominal, (lo, hi) = bzb.nominal(), bzb.bounds()
    np.testing.assert_allclose(problem.descriptors(np.array([math.log(1.3)])), np.clip(1.3 * nominal, lo, hi))
    u_lo, u_hi = problem.bounds()
    assert np.all(problem.descriptors(u_hi) >= np.minimum(hi, nominal * math.exp(u_hi[0])) - 1e-9)
    assert np.all(problem.descriptors(u_hi + 1) == problem.descriptors(u_hi))  # all at their maxima
    assert problem.labels == ["ln_factor"] and problem.nominal().tolist() == [0.0]


def test_each_vel_is_capped_inside_its_velocity_limit_by_twice_its_allowance():
    """Each vel is capped where its motion stays inside its velocity limit by twice the allowance
    (a motion at 100 % runs at its limit, which the measured constraint reads as over): at the
    top factor every vel is on its own cap and the model puts every motion inside by that much."""
    task = builtin_task("pick_and_place")
    _, problem = _setup(task)
    allowance = np.zeros(problem.n_constraints)
    allowance[problem.velocity_slice] = np.linspace(0.002, 0.02, len(task.motions))
    problem.set_noise_allowance(allowance)
    cap = 100.0 * (1.0 - 2.0 * allowance[problem.velocity_slice])
    u_hi = problem.bounds()[1]
    d = problem.descriptors(u_hi).reshape(-1, 3)
    np.testing.assert_allclose(d[:, 1], cap)  # every vel on its own cap at the top factor
    pred = problem.predict(u_hi)
    assert np.all(pred.constraints[problem.velocity_slice] + 2 * allowance[problem.velocity_slice] <= 1e-4)


def test_frozen_caps_keep_the_velocity_read_out_bias_and_no_longer_follow_the_allowance():
    """Frozen, each cap is 1 − 2a − b with b the velocity read-out's bias (additive: sensor noise
    does not grow with the speed): a later allowance moves neither the bounds nor the
    descriptors, and a checkpoint carries them."""
    task = builtin_task("pick_and_place")
    _, problem = _setup(task)
    n = len(task.motions)
    allowance = np.zeros(problem.n_constraints)
    allowance[problem.velocity_slice] = 0.004
    problem.set_noise_allowance(allowance)
    bias = np.linspace(0.0, 0.003, n)
    room = problem.velocity_room(bias)
    np.testing.assert_allclose(room, 1 - 0.008 - bias)
    np.testing.assert_allclose(problem.velocity_room(np.full(n, -0.01)), 1 - 0.008)  # never looser
    problem.set_velocity_caps(room)
    u_hi = problem.bounds()[1]
    d = problem.descriptors(u_hi).reshape(-1, 3)
    np.testing.assert_allclose(d[:, 1], 100.0 * room)
    problem.set_noise_allowance(4 * allowance)  # more repeats, a wider allowance: frozen caps stay
    np.testing.assert_allclose(problem.bounds()[1], u_hi)
    np.testing.assert_allclose(problem.descriptors(u_hi).reshape(-1, 3)[:, 1], 100.0 * room)
    np.testing.assert_allclose(problem.velocity_caps, room)
    with pytest.raises(ValueError, match="one finite share per motion"):
        problem.set_velocity_caps([0.99])


def _slow_nominal_task():
    """A 5 rad J1 move (J2 alongside) at 1 % vel and 2 % accel, an 8 s pause: a nominal so slow
    that the velocity read-out's noise is half of the measured peak (hostile review, session 10)."""
    poses = {"a": [-2.5, -0.8, -1.1, 0.0, -0.8, 0.0], "b": [2.5, -0.5, -1.1, 0.0, -0.8, 0.0]}
    return _task("slow_nominal", poses, [("out", "b", 2, 1), 8.0, ("back", "a", 2, 1)])


def test_caps_are_set_once_from_the_nominal_and_the_answer_is_what_ran():
    """The caps are set once, at the end of the nominal repeats: every command the search ran maps
    to its x (the top factor is the one the cell ran), and a very slow nominal does not shrink
    them (a factor on the 1 % peak read 1.53 there: caps at 0.65, vel 78.6 % where 99.5 % is safe)."""
    task = _slow_nominal_task()
    cell, problem = _setup(task, seed=0)
    run = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=30))
    caps = []
    while run.step() is not None:
        caps.append(None if problem.velocity_caps is None else problem.velocity_caps.tolist())
    res = run.result()
    set_at = [i for i, c in enumerate(caps) if c is not None]
    assert set_at and all(caps[i] == caps[set_at[0]] for i in set_at)  # set once, never moved
    assert np.all(problem.velocity_caps > 0.98)
    assert problem.command(np.asarray(res.x_best)) == res.command
    for c, events, _ in _rerun(task, problem, res.command, 80.0, cycles=6):
        assert events == () and np.max(c[problem.velocity_slice]) < 0


def test_a_tie_of_the_cycle_times_does_not_loop_the_factor_search():
    """A kept factor whose (4 ms-quantised) cycle time ties the best's is still the bracket's
    lower end: the search used to fall back to the best's factor and ask the same midpoint
    until the stagnation stop (long cruise, cell seed 3: 58 identical cycles)."""
    task = _long_cruise_task()
    cell, problem = _setup(task, seed=3)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40)).run()
    assert res.status is OptimisationStatus.CONVERGED and res.cycles < 25, (res.cycles, res.stop_reason)
    assert "stagnation" not in res.stop_reason


def _task(name, poses, steps):
    """A task written from scratch, like a new user's file: ``steps`` are (motion name, target,
    accel, vel) with decel = accel, a pause's duration (s), or an element as it is (a dict); the
    cycle starts at the first pose."""
    from thermopt_core.cell.task import Task

    def element(step):
        if isinstance(step, dict):
            return step
        if isinstance(step, float):
            return {"kind": "pause", "duration_s": step}
        name, target, accel, vel = step
        descriptor = {"accel": accel, "vel": vel, "decel": accel}
        return {"kind": "motion", "name": name, "target": target, "descriptor": descriptor}

    cycle = [element(step) for step in steps]
    return Task.model_validate({"name": name, "poses": poses, "start": next(iter(poses)), "cycle": cycle})


def _long_cruise_task():
    """J1 sweeps of 5.2 rad at a 50 % nominal (a long cruise at full speed once derated) and a
    slow J2 nudge."""
    poses = {
        "l": [-2.6, -0.9, -1.2, 0.0, -0.9, 0.0],
        "r": [2.6, -0.9, -1.2, 0.0, -0.9, 0.0],
        "r2": [2.6, -0.6, -1.2, 0.0, -0.9, 0.0],
    }
    steps = [("sweep", "r", 100, 50), ("nudge", "r2", 10, 8), ("nudge back", "r", 10, 8), 6.0]
    return _task("long_cruise", poses, steps + [("sweep back", "l", 100, 50)])


def test_a_long_full_speed_cruise_does_not_stop_the_factor():
    """The measured velocity constraint is the largest of noisy samples: over a long cruise it
    reads ~3σ high, as much as the cap's 2a, so capped at 1 − 2a the sweeps measured ≈ −a, failed
    the kept test and stopped the factor at 1.99 where the torques allow ~22. With the read-out
    bias in the frozen cap the factor passes full speed; the answer stays inside every limit."""
    task = _long_cruise_task()
    cell, problem = _setup(task, seed=0)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=30)).run()
    assert math.exp(res.x_best[0]) > 10.0, res.stop_reason
    assert problem.velocity_caps is not None and np.all(problem.velocity_caps < 1.0)
    vel = [m.descriptor.vel for m in res.command.motions]
    np.testing.assert_allclose(vel, 100.0 * problem.velocity_caps)  # the sweeps at their caps
    for c, events, _ in _rerun(task, problem, res.command, 80.0, cycles=6):
        assert events == () and np.max(c[problem.velocity_slice]) < 0


@pytest.mark.slow
def test_the_baseline_reaches_past_its_first_full_speed_motion():
    """Generated task 5 (thermally bound): the factor used to stop at 1.90, where its first motion
    reached 100 % vel, while 4.6 is feasible; the noise-free bisection of the full-knowledge
    ceiling (benchmarks/gain_ceiling.py) puts the 0.95 answer at 6.868 s."""
    case = generate_case(5)
    cell, problem = _setup(case.task, t_max=case.t_max_c, seed=0)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=30)).run()
    assert math.exp(res.x_best[0]) > 3.0
    for c, events, truth in _rerun(case.task, problem, res.command, case.t_max_c, cycles=6):
        assert events == () and np.max(c) <= 0
        assert np.max(truth - case.t_max_c) <= 0.5


def test_simple_converges_in_a_handful_of_cycles_inside_the_limits():
    task = builtin_task("simple")
    cell, problem = _setup(task)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40)).run()
    assert res.status is OptimisationStatus.CONVERGED and res.cycles <= 20
    assert res.optimized_cycle_time_s < 0.8 * res.nominal_cycle_time_s
    assert res.limit_events == 0
    for c, events, _ in _rerun(task, problem, res.command, 80.0):
        assert events == () and np.max(c) <= 0


def test_the_answer_is_the_noise_free_boundary_within_the_tolerance():
    """Independent truth: bisection to 1e-5 on a noise-free, jitter-free cell of the same task."""
    task = builtin_task("simple")
    cell, problem = _setup(task)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40)).run()
    quiet, _ = _setup(task, settings=CellSettings(noise=False, plc_jitter=False))
    allowance = problem.noise_allowance()

    def inside(u):
        cmd = problem.command(np.array([u]))
        m = quiet.execute(cmd)
        return not m.events and np.all(problem.measured(m, cmd)[0] + allowance <= 0)

    lo, hi = 0.0, float(problem.bounds()[1][0])
    assert inside(lo) and not inside(hi)
    while hi - lo > 1e-5:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(mid) else (lo, mid)
    # the measured constraints' noise moves the boundary by a fraction of a percent in f
    assert math.exp(res.x_best[0]) == pytest.approx(math.exp(lo), rel=0.02)


@pytest.mark.slow
def test_thermally_bound_generated_task():
    case = generate_case(1)
    cell, problem = _setup(case.task, t_max=case.t_max_c)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40)).run()
    assert res.cycles < 25 and res.optimized_cycle_time_s < res.nominal_cycle_time_s
    for c, events, truth in _rerun(case.task, problem, res.command, case.t_max_c, cycles=6):
        assert events == () and np.max(c) <= 0
        assert np.max(truth - case.t_max_c) <= 0.5


def test_an_infeasible_nominal_is_derated_below_one():
    task = builtin_task("simple")  # J1 ~55 °C at the nominal
    cell, problem = _setup(task, t_max=52.0)
    opt = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    res = opt.run()
    assert np.max(opt.reports[0].constraints) > 0
    assert res.x_best and math.exp(res.x_best[0]) < 1.0
    assert res.optimized_cycle_time_s > res.nominal_cycle_time_s  # slower than the nominal: derated
    for c, events, _ in _rerun(task, problem, res.command, 52.0, cycles=4):
        assert events == () and np.max(c) <= 0


@pytest.mark.parametrize("stop_at", [3, 7, 11])
def test_resume_is_bit_identical(stop_at):
    task = builtin_task("pick_and_place_6kg")
    cfg = OptimisationConfig(max_cycles=30)
    cell, problem = _setup(task, seed=5)
    straight = CellOptimisation(cell, problem, cfg)
    full = straight.run()
    cell, problem = _setup(task, seed=5)
    first = CellOptimisation(cell, problem, cfg)
    for _ in range(stop_at):
        first.step()
    cp = json.loads(json.dumps(first.checkpoint()))
    cell2, problem2 = _setup(task, seed=5)
    resumed = CellOptimisation.resume(cell2, problem2, cp)
    res = resumed.run()
    assert [r.to_dict() for r in resumed.reports] == [r.to_dict() for r in straight.reports]
    assert res.to_dict() == full.to_dict()


def test_the_pipeline_never_ends_slower_than_the_uniform_answer():
    """bzb and two-level run the uniform derating first, on the same cell, and continue from it:
    their cycles count on, their answer is the baseline's or faster, and they say by how much."""
    task = builtin_task("simple")
    for method in ("bzb", "two-level"):
        cell, problem = _setup(task, method=method)
        opt = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=45))
        assert isinstance(opt, TaskOptimisation)
        res = opt.run()
        assert res.uniform_cycle_time_s is not None
        assert res.optimized_cycle_time_s <= res.uniform_cycle_time_s + 1e-12
        assert res.gain_over_uniform >= 0
        assert [r.cycle for r in opt.reports] == list(range(res.cycles))
        assert opt.reports[0].phase == "nominal" and sum(r.phase == "nominal" for r in opt.reports) == 4


def test_a_refused_candidate_runs_the_uniform_answer_until_the_method_has_its_own():
    """Between the uniform stage and the method's first feasible answer, a screened candidate runs
    the uniform answer (measured inside every limit, faster than the task's own settings)."""
    cell, problem = _setup(builtin_task("simple"), method="two-level")
    opt = TaskOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    while opt.main is None:
        assert opt.step() is not None
    assert opt.uniform.best_command is not None
    assert opt.main._fallback == opt.uniform.best_command
    assert opt.main._fallback != type(opt.main._fallback).nominal()
    resumed = TaskOptimisation.resume(*_setup(builtin_task("simple"), method="two-level"), opt.checkpoint())
    assert resumed.main is not None and resumed.main._fallback == opt.uniform.best_command


def test_the_bzb_stage_starts_from_the_descriptors_the_cell_ran():
    """bzb's warm start and best point to beat are the uniform answer's measured command, not
    the factor's map of its x (the caps it ran under are not the final ones before they freeze)."""
    cell, problem = _setup(builtin_task("pick_and_place"), method="bzb")
    opt = TaskOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    while opt.main is None:
        assert opt.step() is not None
    motions = opt.uniform.best_command.motions
    ran = [[m.descriptor.accel, m.descriptor.vel, m.descriptor.decel] for m in motions]
    np.testing.assert_array_equal(opt.main._x0_raw, np.ravel(ran))
    assert opt.main._candidates[opt.uniform.best_key]["x"] == np.ravel(ran).tolist()


def _unsafe_nominal_task():
    """A 15 kg part declared as 1 kg, carried at accel 300 %: the task's own settings and the
    slowest ones both pass a torque peak (hostile review, session 10)."""
    poses = {"a": [-2.0, -0.3, -1.2, 0.0, -0.9, 0.0], "b": [2.0, -0.3, -0.6, 0.0, -0.9, 0.0]}
    grip = {"kind": "gripper", "action": "grip", "mass_kg": 15.0, "duration_s": 0.2}
    grip |= {"declared_mass_kg": 1.0, "com_offset_m": 0.15}
    release = {"kind": "gripper", "action": "release", "duration_s": 0.2}
    steps = [grip, ("go", "b", 300, 100), release, 0.2, ("back", "a", 300, 100)]
    return _task("nominal_unsafe", poses, steps)


def test_nothing_safe_to_run_stays_stopped_through_a_resume_and_a_method_stage():
    """Stopped because even the slowest settings passed a limit, a run resumed from its last
    checkpoint runs nothing more (it used to ask the solver again and pass the peak once more),
    and bzb / two-level do not start a stage that would run the same settings again."""
    task = _unsafe_nominal_task()
    cell, problem = _setup(task, seed=3)
    straight = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    full = straight.run()
    assert full.status is OptimisationStatus.INFEASIBLE and full.limit_events >= 1
    cell, problem = _setup(task, seed=3)
    first = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    while first.step() is not None:
        pass
    cell2, problem2 = _setup(task, seed=3)
    resumed = CellOptimisation.resume(cell2, problem2, json.loads(json.dumps(first.checkpoint())))
    assert resumed.step() is None
    assert json.dumps(resumed.result().to_dict(), default=str) == json.dumps(full.to_dict(), default=str)
    for method in ("bzb", "two-level"):
        cell, problem = _setup(task, method=method, seed=3)
        res = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=40)).run()
        assert res.status is OptimisationStatus.INFEASIBLE
        assert res.limit_events == full.limit_events and res.cycles == full.cycles
        assert "could not start" in res.stop_reason


def test_a_nominal_below_the_floor_does_not_raise_the_lowest_factor():
    """The factor's range starts where every descriptor sits at its floor (the smallest
    floor / nominal), not the largest: a 1 % vel motion (floor 5 %) had put every other motion
    at 5 × its nominal at the lowest factor, over the thermal limit, and the run ended
    infeasible (hostile review, session 10; bzb found 5.65 s)."""
    poses = {
        "a": [-2.6, -0.9, -1.2, 0.0, -0.9, 0.0],
        "b": [2.6, -0.9, -1.2, 0.0, -0.9, 0.0],
        "c": [2.6, -0.9, -1.2, 3.0, -0.9, 0.0],
        "d": [2.0, -0.9, -1.2, 3.0, -0.9, 0.0],
    }
    steps = [("full", "b", 80, 100), ("tri", "c", 3, 100), ("slow", "d", 3, 1), ("back", "a", 50, 50)]
    task = _task("mixed_regimes", poses, steps)
    cell, problem = _setup(task, seed=0)
    lo = problem.bounds()[0][0]
    floors = UniformFactor._descriptor_bounds(problem)[0]
    np.testing.assert_allclose(problem.descriptors(np.array([lo])), floors)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40)).run()
    assert res.status is OptimisationStatus.CONVERGED and res.x_best and math.exp(res.x_best[0]) < 5.0
    for c, events, truth in _rerun(task, problem, res.command, 80.0, cycles=4):
        assert events == () and np.max(c) <= 0 and np.max(truth) <= 80.5


def test_the_pipeline_resumes_bit_identically_in_either_stage():
    task = builtin_task("simple")
    cfg = OptimisationConfig(max_cycles=30)

    def make():
        cell, problem = _setup(task, method="bzb", seed=2)
        return cell, problem

    cell, problem = make()
    straight = TaskOptimisation(cell, problem, cfg)
    full = straight.run()
    for stop_at in (5, 20):
        cell, problem = make()
        first = TaskOptimisation(cell, problem, cfg)
        for _ in range(stop_at):
            first.step()
        cp = json.loads(json.dumps(first.checkpoint()))
        cell2, problem2 = make()
        resumed = TaskOptimisation.resume(cell2, problem2, cp)
        res = resumed.run()
        assert [r.to_dict() for r in resumed.reports] == [r.to_dict() for r in straight.reports]
        assert res.to_dict() == full.to_dict()


def test_cancel_stops_and_keeps_the_best():
    cell, problem = _setup(builtin_task("simple"))
    opt = CellOptimisation(cell, problem)
    for _ in range(6):
        opt.step()
    opt.cancel()
    assert opt.step() is None and opt.result().status is OptimisationStatus.CANCELLED
    assert opt.result().cycles == 6


def test_bad_inputs_name_the_field():
    task = builtin_task("simple")
    with pytest.raises(ValueError, match="method"):
        make_problem("fastest", task, default_rx90(), default_thermal_model())
    with pytest.raises(ValueError, match="confidence"):
        UniformFactor(task, default_rx90(), default_thermal_model(), confidence=1.0)
    with pytest.raises(ValueError, match="noise_repeats"):
        OptimisationConfig(noise_repeats=1)
    with pytest.raises(ValueError, match="solver"):
        OptimisationConfig(solver="simplex")


@pytest.mark.parametrize("solver", ["newuoa", "newuoa-bound"])
def test_a_single_motion_task_runs_two_level_with_newuoa(solver):
    """One motion is one two-level parameter, and NLopt's NEWUOA needs two: the run used to end in
    ``nlopt.invalid_argument`` after its uniform stage (hostile review, session 11); it now runs
    BOBYQA there and ends with an answer."""
    poses = {
        "a": [0.0, -1.0, -1.2, 0.0, -0.8, 0.0],
        "b": [1.0, -0.8, -1.4, 0.0, -0.8, 0.0],
        "c": [-1.0, -0.8, -1.4, 0.0, -0.8, 0.0],
    }
    loop = {"kind": "motion", "name": "loop", "target": "a", "path": "via", "via": ["b", "c"]}
    task = _task("single_loop", poses, [loop | {"descriptor": {"accel": 30, "vel": 40, "decel": 30}}])
    cell, problem = _setup(task, method="two-level")
    config = OptimisationConfig(max_cycles=14, solver=solver)
    res = make_optimisation("two-level", cell, problem, config).run()
    assert res.optimized_cycle_time_s <= res.uniform_cycle_time_s and not res.events


def test_a_limit_above_the_identified_range_holds_in_truth():
    """J1 reversals of 0.15 rad with 3 kg at T_max 95 °C, 7 K above J1's hottest identification run
    (hostile review, session 11): the answer ended +1.0 K over in truth, the copper resistance's
    rise missing from eq. 1; the bound's extrapolation allowance keeps it inside."""
    poses = {"a": [0.0, -1.0, -1.2, 0.0, -0.8, 0.0], "b": [0.15, -1.0, -1.2, 0.0, -0.8, 0.0]}
    grip = {"kind": "gripper", "action": "grip", "mass_kg": 3.0, "duration_s": 0.0}
    release = {"kind": "gripper", "action": "release", "duration_s": 0.0}
    task = _task("j1_tiny", poses, [grip, ("j1 out", "b", 30, 40), ("j1 back", "a", 30, 40), release])
    cell, problem = _setup(task, t_max=95.0, seed=0)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=30)).run()
    assert res.optimized_cycle_time_s < res.nominal_cycle_time_s
    truths = [truth for _, events, truth in _rerun(task, problem, res.command, 95.0) if not events]
    assert len(truths) == 8 and max(float(np.max(t)) for t in truths) <= 95.0


def test_a_part_too_heavy_to_hold_at_any_speed_has_one_event_cycle_only():
    """20 kg declared as 2 kg on a flat arm: the nominal passes J2's peak, and the identified mass
    says the slowest settings would too (static torque). The run stops there, one event cycle, where
    it used to run the slowest settings into the same event (hostile review, session 11)."""
    poses = {
        "a": [-0.8, -1.5708, 0.0, 0.0, 0.0, 0.0],
        "b": [0.8, -1.5708, 0.0, 0.0, 0.0, 0.0],
        "up": [0.0, -0.3, -1.2, 0.0, -0.8, 0.0],
    }
    grip = {"kind": "gripper", "action": "grip", "mass_kg": 20.0, "declared_mass_kg": 2.0, "duration_s": 0.3}
    release = {"kind": "gripper", "action": "release", "duration_s": 0.3}
    steps = [("to a", "a", 100, 100), grip, ("carry flat", "b", 30, 40), release, ("back up", "up", 30, 40)]
    task = _task("overload_hold", {"up": poses["up"], "a": poses["a"], "b": poses["b"]}, steps)
    cell, problem = _setup(task)
    res = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=20)).run()
    assert res.status is OptimisationStatus.INFEASIBLE and res.cycles == 1, (res.cycles, res.stop_reason)
    assert "slowest ones over a hard limit" in res.stop_reason


@pytest.mark.slow
def test_a_two_level_stage_on_a_nominal_over_t_max_runs_cooler_motions_of_its_own():
    """Wrist reversals at T_max 74.5 °C, below the nominal's J4. The two-level range started at
    the nominal's heat, so the screen refused every candidate (150 cycles, hostile review,
    session 11); it now reaches below it (the uniform stage measured the nominal over T_max), and
    the stage runs candidates with a motion cooler than its nominal. Whichever answer stands,
    its measured figures count every cycle run at its settings, in both stages."""
    poses = {"a": [0.0, -0.8, -1.4, -4.4, 1.9, -4.4], "b": [0.0, -0.8, -1.4, 4.4, -1.7, 4.4]}
    grip = {"kind": "gripper", "action": "grip", "mass_kg": 4.0, "duration_s": 0.05, "com_offset_m": 0.15}
    release = {"kind": "gripper", "action": "release", "duration_s": 0.05}
    task = _task("wrist_hot", poses, [grip, ("wrist out", "b", 30, 40), release, ("wrist back", "a", 30, 40)])
    cell, problem = _setup(task, method="two-level", t_max=74.5, seed=0)
    opt = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=200))
    res = opt.run()
    assert np.min(problem.bounds()[0]) < 0.0
    own = [r for r in opt.reports if r.problem == "two-level" and r.executed == "candidate"]
    assert own and any(min(r.x) < 0.0 for r in own)
    assert res.optimized_cycle_time_s <= res.uniform_cycle_time_s and not res.events
    if res.answer_source == "uniform":
        # Every run of those settings, the two-level stage's incumbent runs of them included.
        key = opt.uniform.best_key
        assert (
            res.measured_at_best["n"]
            == len(opt.main.times[key])
            >= opt.uniform.result().measured_at_best["n"]
        )


@pytest.mark.slow
def test_a_method_after_an_infeasible_baseline_stops_after_one_window():
    """A 10 kg billet declared 3 kg heaved over the shoulder at T_max 48 °C: nothing is inside T_max.
    The uniform stage stops infeasible after a few cycles; two-level ran on for all 200 cycles, every
    one over the limit (review, session 12). It now stops after its stagnation window."""
    from thermopt_core.cell import load_task

    task = load_task(
        {
            "name": "heave10",
            "poses": {
                "floor": [-0.9, -1.9, 0.3, 0.2, -1.3, 0.0],
                "over": [0.1, -0.2, -2.1, -0.3, -0.7, 1.0],
                "chuck": [1.0, -1.1, -0.9, 0.0, -1.0, 0.5],
            },
            "start": "floor",
            "cycle": [
                {
                    "kind": "gripper",
                    "action": "grip",
                    "mass_kg": 10.0,
                    "declared_mass_kg": 3.0,
                    "com_offset_m": 0.15,
                    "duration_s": 0.3,
                },
                {
                    "kind": "motion",
                    "name": "heave",
                    "target": "chuck",
                    "path": "via",
                    "via": ["over"],
                    "descriptor": {"accel": 40, "vel": 50, "decel": 40},
                },
                {"kind": "gripper", "action": "release", "duration_s": 0.3},
                {"kind": "plc_wait", "name": "machining", "mean_s": 12.0, "std_s": 2.0, "min_s": 8.0},
                {
                    "kind": "motion",
                    "name": "return",
                    "target": "floor",
                    "descriptor": {"accel": 40, "vel": 50, "decel": 40},
                },
            ],
        }
    )
    cell, problem = _setup(task, method="two-level", t_max=48.0, seed=0)
    opt = make_optimisation("two-level", cell, problem, OptimisationConfig(max_cycles=200))
    res = opt.run()
    assert opt.uniform.status is OptimisationStatus.INFEASIBLE
    assert res.status is OptimisationStatus.INFEASIBLE and res.cycles <= opt.uniform.cycle + 60
    assert "after the earlier stage found none" in res.stop_reason


@pytest.mark.parametrize("status", ["converged", "budget", "cancelled"])
def test_the_status_message_says_when_the_uniform_answer_stands(status):
    """Review 15: a two-level run whose own stage kept nothing said "the solver converged … with a
    feasible answer", the answer being the uniform derating's."""
    from thermopt_core.optimize.results import OptimisationResult

    def result(problem, source):
        return OptimisationResult(
            problem=problem, task="t", x_best=[], command=None, nominal_cycle_time_s=2.0,
            optimized_cycle_time_s=1.9, cycles=60, violations=0, screened=3, max_true_transient_c=None,
            true_stabilized_temperature_c=None, t_max_c=[80.0], stop_reason="", labels=[],
            status=OptimisationStatus(status), answer_source=source,
        )  # fmt: skip

    stands = result("two-level", "uniform").status_message
    assert "uniform derating's settings are the answer" in stands and "with a feasible answer" not in stands
    own = result("two-level", "two-level").status_message
    assert own == OptimisationStatus(status).message == result("uniform", "uniform").status_message


def test_a_bzb_stage_with_nothing_to_do_says_it_did_not_run():
    """Review 17: on a task whose uniform answer has every descriptor at its hardware maximum the
    bzb stage never runs, yet the result said "the method's search converged … without a feasible
    answer faster than the uniform derating"; it now says the stage did not run, and why."""
    from thermopt_core.cell import load_task

    loop = {
        "name": "one_loop",
        "poses": {
            "home": [-0.8, -0.90, -1.30, 0.0, -0.90, 0.0],
            "v1": [-0.3, -0.60, -1.60, 0.3, -1.00, 0.5],
            "v2": [0.3, -0.80, -1.20, 0.0, -0.80, 1.0],
            "v3": [0.8, -0.50, -1.70, -0.3, -1.10, 0.5],
        },
        "start": "home",
        "cycle": [
            {
                "kind": "motion",
                "name": "loop",
                "target": "home",
                "path": "via",
                "via": ["v1", "v2", "v3"],
                "descriptor": {"accel": 30, "vel": 40, "decel": 30},
            }
        ],
    }
    task = load_task(json.dumps(loop))
    thermal = default_thermal_model()
    problem = make_problem("bzb", task, default_rx90(), thermal)
    res = make_optimisation("bzb", SimulatedCell(task, thermal_model=thermal, seed=1), problem).run()
    assert res.answer_source == "uniform" and not res.method_ran and res.x_best == []
    assert "hardware maximum" in res.stop_reason and "bzb did not run" in res.stop_reason
    assert res.status_message.startswith("the bzb stage did not run")
