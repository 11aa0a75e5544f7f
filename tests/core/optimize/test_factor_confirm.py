"""The factor search's confirmation of a factor measured inside but not kept (review 18, M1)."""

import math
from pathlib import Path

import numpy as np

from thermopt_core.cell import SimulatedCell, task_from_name_or_file
from thermopt_core.optimize.factor_search import CONFIRM_REPEATS, FactorSearch
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig, OptimisationStatus
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

DATA = Path(__file__).parents[1] / "data"


def _uniform_run(task_file: str, seed: int):
    """``--method uniform`` on a task of tests/core/data at cell ``seed`` (default budget but 60)."""
    task = task_from_name_or_file(str(DATA / task_file))
    thermal = default_thermal_model()
    problem = make_problem("uniform", task, default_rx90(), thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=seed)
    return make_optimisation("uniform", cell, problem, OptimisationConfig(max_cycles=60)).run()


def _search(boundary=0.5):
    return FactorSearch(-1.0, 1.0, 0.0, lambda u: u - boundary)


def test_a_factor_measured_inside_but_not_kept_is_run_again_before_it_closes_the_bracket():
    s = _search()
    u = float(s.ask()[0])
    for _ in range(CONFIRM_REPEATS):
        s.tell(1.0, np.zeros(1), feasible=False, screened=False, inside=True)
        assert s.confirming and s.hi is None
        assert float(s.ask()[0]) == u  # the same factor again, not a new one
    s.tell(1.0, np.zeros(1), feasible=False, screened=False, inside=True)
    assert not s.confirming and s.hi == u  # the confirmations used up: now a failure


def test_a_confirmation_that_keeps_the_factor_raises_the_bracket_and_one_over_ends_it():
    s = _search()
    u = float(s.ask()[0])
    s.tell(1.0, np.zeros(1), inside=True)
    s.ask()
    s.tell(1.0, np.zeros(1), feasible=True, inside=True)
    assert s.lo == u and s.hi is None and s.confirms == 0
    v = float(s.ask()[0])
    s.tell(1.0, np.ones(1), inside=False)  # measured over: no confirmation
    assert s.hi == v and not s.confirming


def test_a_screened_factor_is_not_confirmed_and_the_state_round_trips():
    s = _search()
    u = float(s.ask()[0])
    s.tell(1.0, np.zeros(1), screened=True, inside=True)
    assert s.hi == u and s.hi_screened and not s.confirming
    s.ask()
    s.tell(1.0, np.zeros(1), inside=True)
    again = FactorSearch(-1.0, 1.0, 0.0, lambda u: u - 0.5, state=s.state())
    assert again.confirming and again.confirms == 1 and float(again.ask()[0]) == float(s.ask()[0])


def test_a_velocity_cap_read_inside_by_less_than_one_cycle_does_not_close_the_bracket():
    """Review 18's J1 swing on cell seed 4 closed at 9.272 s (f 2.49, where every motion reaches
    its vel cap) while seeds 3 and 5–12 reach 5.39 s: a faster factor measured inside by less than
    one cycle's velocity allowance became the upper end, and the screen refused every factor
    between. Fails without the confirmations and the screen's allowance at the best point."""
    res = _uniform_run("j1_swing_5via.json", 4)
    assert res.status is OptimisationStatus.CONVERGED
    assert res.limit_events == 0
    assert res.optimized_cycle_time_s < 5.5, res.optimized_cycle_time_s  # 9.272 before; seed 5: 5.396
    assert math.isfinite(res.x_best[0])


def test_the_read_out_noise_is_measured_from_the_samples_second_differences():
    """A bang-zero-bang q̇ with a known σ: the MAD of the second differences recovers it."""
    from types import SimpleNamespace

    from thermopt_core.optimize.measured import velocity_read_out_sigma

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 4.0, 0.004)
    true = np.stack([np.clip(3.0 * t, 0, 2.0) * (t < 3.0), np.sin(t), np.zeros_like(t)], axis=1)
    sigma = np.array([0.002, 0.005, 0.001])
    m = SimpleNamespace(qd=true + rng.normal(0.0, 1.0, true.shape) * sigma)
    est = velocity_read_out_sigma(m)
    assert np.allclose(est, sigma, rtol=0.06), est


def test_the_vel_caps_keep_at_least_the_measured_read_out_noise():
    task = task_from_name_or_file(str(DATA / "wrist_reversals_100.json"))
    problem = make_problem("uniform", task, default_rx90(), default_thermal_model())
    floor = np.full(len(problem.motions), 0.001)
    assert np.allclose(problem.velocity_room(None, floor), 1.0 - 2.0 * floor)
    assert np.allclose(problem.velocity_room(None, None), 1.0)  # no allowance measured yet


def test_caps_from_an_unluckily_tight_nominal_scatter_do_not_stop_the_factor():
    """Review 18's wrist task on cell seed 41: four nominal repeats read a velocity spread 1/10 of
    the read-out noise, the caps kept almost no room, and no capped factor was kept: 7.936 s,
    slower than the task's own 7.932 s, where seeds 24 and 40–45 keep 7.32–7.34 s."""
    res = _uniform_run("wrist_reversals_100.json", 41)
    assert res.limit_events == 0
    assert res.optimized_cycle_time_s < 7.4, res.optimized_cycle_time_s


def test_a_best_point_inside_by_less_than_its_allowance_does_not_close_the_bracket_at_once():
    """Review 19: an 11 kg part declared as 2.5 kg; one of four nominal repeats read 0.01 high, the
    torque allowance started at 0.043, and the best kept point was the nominal, inside by less.
    With the screen's allowance at the best point, a torque that grows with f puts the model's
    boundary at the best factor itself; the search stepped one tolerance, was refused twice and
    closed its bracket at the task's own settings (7.920 s on cell seeds 3 and 7, where seed 0 keeps
    7.35 s). A boundary within a tolerance of the best is no information: a small step, then
    bisection, while the repeats shrink the allowance."""
    res = _uniform_run("heavy_part_under_declared.json", 3)
    assert res.limit_events == 0
    assert res.optimized_cycle_time_s < 0.98 * res.nominal_cycle_time_s, res.optimized_cycle_time_s
