"""What a run's confidence costs (issue 14, review 20 M2): stated by every finished run."""

import math

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize import confidence_cost as cc
from thermopt_core.optimize.modifier import ModifierAdaptation
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def _run(task, t_max, method="uniform", confidence=0.95, seed=3, cycles=30):
    thermal = default_thermal_model().with_limits(t_max_c=t_max)
    problem = make_problem(method, task, default_rx90(), thermal, confidence=confidence)
    cell = SimulatedCell(task, thermal_model=thermal, seed=seed)
    opt = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=cycles))
    return opt, opt.run()


def test_the_ratios_split_the_cost_into_the_band_and_eq1s_bias():
    c = cc.ConfidenceCost(0.95, 5.0, 4.9, 4.4)
    assert c.cost == pytest.approx(5.0 / 4.4 - 1)
    assert c.band_cost == pytest.approx(5.0 / 4.9 - 1)
    assert c.bias_cost == pytest.approx(4.9 / 4.4 - 1)
    assert (1 + c.band_cost) * (1 + c.bias_cost) == pytest.approx(1 + c.cost)
    d = cc.ConfidenceCost(0.95, 5.0, None, 4.4).to_dict()
    assert d["band_cost"] is None and d["bias_cost"] is None and d["cost"] == pytest.approx(5.0 / 4.4 - 1)


def test_each_level_reproduces_what_the_answer_measured_there():
    """The modifier at a level κ moves the thermal offsets learnt at c by the answer's measured
    κ-rows − c-rows, less the model's same difference: at the answer the corrected model at κ
    reads what the corrected model at c reads plus exactly what the measurement says κ adds."""
    opt, res = _run(builtin_task("simple"), 52.0)
    assert res.best_cycle is not None
    problem, x = opt.problem, np.asarray(opt.best_x, dtype=float)
    mod = ModifierAdaptation(problem.n_constraints, opt.modifier.ratio)
    mod.restore(opt.modifier.state())
    opt._anchor_at_best(mod)
    rec = opt._candidates[opt.best_key]
    rows_c = np.asarray(rec["thermal_rows"])
    th = problem.thermal_slice
    at_c = mod.correct(problem.predict(x))[1][th]
    for level in cc.LEVELS:
        moved = cc._level_modifier(problem, mod, x, level, rec["thermal_levels"], rows_c)
        with cc._at_level(problem, level):
            at_level = moved.correct(problem.predict(x))[1][th]
        measured = np.asarray(rec["thermal_levels"][str(level)]) - rows_c
        np.testing.assert_allclose(at_level - at_c, measured, atol=1e-12)
        if level == cc.CENTRE:
            assert np.all(measured <= 1e-12)  # the band's centre reads no hotter than its bound
        # (eq. 1's own point may: where the discrepancy term says it over-predicts)
    assert problem.confidence == 0.95  # (restored after every level)


def test_a_thermally_bound_run_states_its_cost_and_reproduces_its_answer_at_the_confidence():
    opt, res = _run(builtin_task("simple"), 52.0)
    cost = res.confidence_cost
    assert cost is not None and cost["confidence"] == 0.95
    # the corrected model searched at c from the answer lands on the answer's expected cycle
    assert cost["at_confidence_s"] == pytest.approx(res.optimized_cycle_time_s, rel=0.02)
    assert cost["band_cost"] >= -1e-3  # the band's width never buys time
    # (the total's sign is the task's: eq. 1's bias on `simple` at 52 °C roughly offsets the band)
    assert cost["cost"] == pytest.approx((1 + cost["band_cost"]) * (1 + cost["bias_cost"]) - 1)
    # the point estimate's settings, judged by the band's centre: over T_max where eq. 1's bias
    # costs time (eq. 1 under-predicts), under it where the bias saves time
    over, bias = cost["point_estimate_over_k"], cost["bias_cost"]
    assert over is not None and abs(bias) > 1e-4 and (over > 0) == (bias > 0)
    assert opt.result().confidence_cost == cost  # stated once, the same on every call


def test_the_cli_line_reads_the_cost_in_words():
    from thermopt_core.cli.optimize import confidence_cost_line

    base = {"at_confidence_s": 5.0, "at_centre_s": 4.9, "at_point_estimate_s": 4.4}
    line = confidence_cost_line(
        base
        | {
            "confidence": 0.995,
            "cost": 0.132,
            "band_cost": 0.016,
            "bias_cost": 0.114,
            "point_estimate_over_k": 2.9,
        }
    )
    assert line.startswith("confidence 99.5 % costs +13.2 % of cycle time against eq. 1's point estimate")
    assert "expected 2.90 K over T_max" in line
    line = confidence_cost_line(
        base
        | {
            "confidence": 0.95,
            "cost": -0.0004,
            "band_cost": 0.01,
            "bias_cost": -0.0104,
            "point_estimate_over_k": -0.3,
        }
    )
    assert "costs +0.0 %" in line and "-0.0" not in line and "0.30 K under T_max" in line
    line = confidence_cost_line(
        base
        | {
            "confidence": 0.95,
            "cost": -0.007,
            "band_cost": 0.01,
            "bias_cost": -0.017,
            "point_estimate_over_k": -0.3,
        }
    )
    assert "saves 0.7 % of cycle time" in line
    line = confidence_cost_line(
        base
        | {
            "confidence": 0.95,
            "cost": None,
            "band_cost": 0.01,
            "bias_cost": None,
            "at_point_estimate_s": None,
        }
    )
    assert "not stated" in line and "band's width +1.0 %" in line and "no point inside every limit" in line


def test_a_torque_bound_run_pays_nothing_for_its_confidence():
    _, res = _run(builtin_task("pick_and_place_6kg"), 80.0)
    cost = res.confidence_cost
    assert cost is not None and abs(cost["cost"]) <= 2e-3
    assert res.true_margin_k is not None and min(res.true_margin_k) > 3.0  # far from T_max


def test_the_point_estimate_states_no_cost_and_nor_does_an_unfinished_run():
    opt, res = _run(builtin_task("simple"), 52.0, confidence=0.0, cycles=12)
    assert res.confidence_cost is None and res.to_dict()["confidence_cost"] is None
    thermal = default_thermal_model().with_limits(t_max_c=52.0)
    task = builtin_task("simple")
    problem = make_problem("uniform", task, default_rx90(), thermal)
    opt = make_optimisation("uniform", SimulatedCell(task, thermal_model=thermal, seed=3), problem)
    for _ in range(8):
        opt.step()
    assert opt.result().confidence_cost is None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [4, 7])
def test_the_stated_cost_is_what_a_second_run_at_the_point_estimate_measures(seed):
    """Review 20 M2 measured the cost by running twice (+12.8 % on a hot J1 shuttle); a run now
    states it. On generated thermally bound tasks the stated figure is the measured one within
    the factor search's own resolution."""
    case = generate_case(seed, bound="thermal")
    _, at95 = _run(case.task, case.t_max_c, cycles=40)
    _, at0 = _run(case.task, case.t_max_c, confidence=0.0, cycles=40)
    measured = at95.optimized_cycle_time_s / at0.optimized_cycle_time_s - 1
    stated = at95.confidence_cost["cost"]
    assert math.isfinite(stated)
    assert abs(stated - measured) <= 0.01 + 0.25 * abs(measured)
