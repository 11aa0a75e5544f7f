"""Noise allowances from repeats, expected PLC waits and cycle times, the modifier, the bridge."""

import math

import numpy as np
import pytest
from scipy import stats

from thermopt_core.cell import CellSettings, CycleCommand, PlcWait, SimulatedCell, builtin_task
from thermopt_core.optimize.bridge import ReplayMismatch, SolverBridge, SolverFinished
from thermopt_core.optimize.driver import InnerSolverSettings
from thermopt_core.optimize.expected import ExpectedWaits, deterministic_time_s, expected_wait_s
from thermopt_core.optimize.modifier import ModifierAdaptation
from thermopt_core.optimize.noise import NoiseEstimate, allowance_from_scatter, pooled_scatter
from thermopt_core.optimize.penalties import make_strategy
from thermopt_core.robot import CONTROLLER_PERIOD_S


def test_pooled_scatter_is_the_within_group_standard_deviation():
    a = np.array([[1.0, 10.0], [3.0, 14.0]])  # group means 2, 12
    b = np.array([[5.0, 0.0], [5.0, 0.0], [8.0, 3.0]])  # group means 6, 1
    sigma, dof = pooled_scatter([a, b, np.array([[99.0, 99.0]])])  # a single cycle adds nothing
    ss = np.array([1 + 1 + 1 + 1 + 4, 4 + 4 + 1 + 1 + 4])
    assert dof == 3
    np.testing.assert_allclose(sigma, np.sqrt(ss / 3))


def test_allowance_is_z_times_the_upper_confidence_bound_of_sigma():
    sigma = np.array([0.01, 0.002])
    got = allowance_from_scatter(sigma, 5, z=3.0, sigma_confidence=0.95)
    np.testing.assert_allclose(got, 3.0 * sigma * math.sqrt(5 / stats.chi2.ppf(0.05, 5)))
    assert np.all(got > 3.0 * sigma)  # few repeats: the bound is above the estimate
    with pytest.raises(ValueError, match="dof"):
        allowance_from_scatter(sigma, 0)


def test_noise_estimate_covers_a_known_scatter_and_round_trips():
    rng = np.random.default_rng(11)
    est = NoiseEstimate()
    for key in ("a", "b", "c"):
        centre = rng.normal(size=3)
        for _ in range(8):
            est.add(key, centre + rng.normal(0, [0.01, 0.001, 0.1]))
    sigma, dof = est.scatter()
    np.testing.assert_array_equal(dof, [21, 21, 21])  # per constraint (no outlier here)
    np.testing.assert_allclose(sigma, [0.01, 0.001, 0.1], rtol=0.35)
    again = NoiseEstimate.from_dict(est.to_dict())
    np.testing.assert_array_equal(again.allowance(), est.allowance())


@pytest.mark.parametrize(
    "wait",
    [
        PlcWait(mean_s=1.0, std_s=0.3, min_s=0.8),
        PlcWait(mean_s=0.5, std_s=0.2, min_s=0.0, distribution="uniform"),
        PlcWait(mean_s=0.6, std_s=0.4, min_s=0.5, distribution="uniform"),
        PlcWait(mean_s=0.25, std_s=0.0),
        PlcWait(mean_s=0.3013, std_s=0.0),
    ],
)
def test_expected_wait_on_the_tick_grid_matches_monte_carlo(wait):
    """E[⌈max(min, X)/dt⌉]·dt against 400,000 seeded draws counted the way the cell counts them."""
    rng = np.random.default_rng(5)
    n = 400_000
    if wait.std_s == 0:
        x = np.full(n, max(wait.mean_s, wait.min_s))
    elif wait.distribution == "normal":
        x = np.maximum(wait.min_s, rng.normal(wait.mean_s, wait.std_s, n))
    else:
        x = np.maximum(wait.min_s, rng.uniform(wait.mean_s - wait.std_s, wait.mean_s + wait.std_s, n))
    dt = CONTROLLER_PERIOD_S
    ticks = np.ceil(x / dt - 1e-9) * dt
    se = max(ticks.std() / math.sqrt(n), 1e-12)
    assert abs(expected_wait_s(wait, dt) - ticks.mean()) < 4 * se + 1e-9
    assert expected_wait_s(wait, dt) >= wait.expected_s - 1e-12  # rounding up never shortens


@pytest.mark.slow
def test_expected_cycle_time_matches_the_mean_of_200_cycles():
    """The issue's check: the expected cycle time of a setting (one cycle's deterministic part,
    the waits at their expectation) is within 1 % (here far better) of 200 simulated cycles."""
    task = builtin_task("load_unload")
    cell = SimulatedCell(task, settings=CellSettings(noise=False), seed=9)
    waits = ExpectedWaits(task)
    first = cell.execute(CycleCommand.nominal())
    expected = deterministic_time_s(first) + waits.total_s
    times = [first.cycle_time_s] + [cell.execute(CycleCommand.nominal()).cycle_time_s for _ in range(199)]
    mean, se = float(np.mean(times)), float(np.std(times) / math.sqrt(200))
    assert abs(expected - mean) / mean < 0.01
    assert abs(expected - mean) < 4 * se


def test_measured_waits_that_contradict_the_declaration_replace_it():
    task = builtin_task("load_unload")
    lying = task.model_copy(
        update={
            "cycle": [
                s.model_copy(update={"mean_s": s.mean_s * 2}) if s.kind == "plc_wait" else s
                for s in task.cycle
            ]
        }
    )
    declared = ExpectedWaits(lying)
    honest = ExpectedWaits(task)
    cell = SimulatedCell(task, seed=2)  # the cell draws the true (shorter) waits
    for _ in range(30):
        declared.observe(cell.execute())
    np.testing.assert_allclose(declared.expected_s, honest.declared, rtol=0.1)
    assert declared.total_s < 0.8 * float(np.sum(declared.declared))


def test_modifier_learns_a_factor_for_ratios_and_an_offset_for_the_rest():
    mod = ModifierAdaptation(3, ratio=np.array([False, True, True]))
    pred = np.array([-0.5, -0.5, -0.2])  # ratios 0.5 and 0.8
    meas = np.array([-0.4, -0.25, -0.2])  # the first limit is at 0.75: a factor 1.5
    mod.update(10.0, pred, 10.2, meas)
    np.testing.assert_allclose(mod.scale, [1.0, 1.5, 1.0])
    np.testing.assert_allclose(mod.bias_c, [0.1, 0.0, 0.0])
    # At a faster point the model predicts a ratio of 0.7: corrected 1.05, over the limit.
    np.testing.assert_allclose(mod.apply(np.array([-0.6, -0.3, -0.2])), [-0.5, 0.05, -0.2])
    mod.raise_to(2, -0.2, 0.04)  # an event: the limit was passed where 0.8 was predicted
    assert mod.scale[2] == pytest.approx(1.04 / 0.8)


def _bridge(replay=()):
    lower, upper = np.full(2, -2.0), np.full(2, 2.0)
    return SolverBridge(
        np.array([1.0, -1.0]),
        lower,
        upper,
        make_strategy("augmented-lagrangian", 1),
        InnerSolverSettings(solver="cobyla", rho_begin=0.2, rho_end=1e-6, max_inner_evals=200),
        replay=replay,
    )


def _answer(x):
    return float((x[0] - 0.3) ** 2 + (x[1] + 0.2) ** 2), np.array([x[0] + x[1] - 1.0])


def test_bridge_steps_the_solver_and_replays_its_log_bit_for_bit():
    bridge, log = _bridge(), []
    for _ in range(25):
        x = bridge.ask()
        f, c = _answer(x)
        log.append({"x": x.tolist(), "f": f, "c": c.tolist()})
        bridge.tell(f, c)
    following = bridge.ask()
    bridge.close()
    replayed = _bridge(replay=log)
    assert np.array_equal(replayed.ask(), following)  # the log fed back without reaching the caller
    replayed.close()
    tampered = [dict(e) for e in log]
    tampered[3]["x"] = [9.0, 9.0]
    with pytest.raises(ReplayMismatch):
        _bridge(replay=tampered).ask()


def test_bridge_reports_when_the_solver_has_finished():
    bridge = _bridge()
    with pytest.raises(SolverFinished):
        for _ in range(2000):
            bridge.tell(*_answer(bridge.ask()))
    assert bridge.stop_reason
