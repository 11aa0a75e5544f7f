"""One outlier cycle does not set every allowance (issue 14; review 16b item 3b).

The pooled scatter leaves out, per constraint, a group's cycle whose studentised deleted
residual passes Student's t at the false-alarm rate (:mod:`thermopt_core.optimize.noise`)."""

import dataclasses
import json

import numpy as np
import pytest
from scipy import stats

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.noise import (
    DEFAULT_OUTLIER_ALPHA,
    NoiseEstimate,
    allowance_from_scatter,
    pooled_scatter,
    robust_scatter,
)
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig, OptimisationStatus
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def test_an_outlier_in_a_group_of_four_is_left_out_and_sigma_is_the_others():
    rng = np.random.default_rng(3)
    g = -0.5 + rng.normal(0, 0.002, (4, 3))
    clean = g.copy()
    g[2, 1] = 0.5  # one sample at 1.5x the peak: the peak-torque ratio reads +0.5
    r = robust_scatter([g])
    assert r.excluded[0].tolist() == [
        [False, False, False],
        [False, False, False],
        [False, True, False],
        [False] * 3,
    ]
    np.testing.assert_array_equal(r.dof, [3, 2, 3])  # the excluded cycle takes its dof with it
    others = np.delete(clean[:, 1], 2)
    np.testing.assert_allclose(r.sigma[1], others.std(ddof=1), rtol=1e-12)
    np.testing.assert_allclose(r.sigma[[0, 2]], pooled_scatter([clean])[0][[0, 2]], rtol=1e-12)
    # The test statistic is the studentised deleted residual, its critical value Student's t.
    t = (g[2, 1] - others.mean()) / (others.std(ddof=1) * np.sqrt(1 + 1 / 3))
    np.testing.assert_allclose(r.t[0, 1], abs(t), rtol=1e-9)
    np.testing.assert_allclose(r.critical[0, 1], stats.t.ppf(1 - DEFAULT_OUTLIER_ALPHA / 8, 2), rtol=1e-12)


def test_clean_groups_give_the_plain_pooled_sigma():
    rng = np.random.default_rng(7)
    groups = [rng.normal(size=3) + rng.normal(0, [0.01, 0.001, 0.1], (n, 3)) for n in (4, 2, 5, 1, 3)]
    r = robust_scatter(groups)
    sigma, dof = pooled_scatter(groups)
    assert not any(e.any() for e in r.excluded)
    np.testing.assert_array_equal(r.sigma, sigma)  # to the bit
    np.testing.assert_array_equal(r.dof, [dof] * 3)
    np.testing.assert_array_equal(allowance_from_scatter(r.sigma, r.dof), allowance_from_scatter(sigma, dof))


def test_the_excluded_allowance_is_the_one_of_the_other_cycles_and_not_below_it():
    """Leaving a cycle out gives exactly the allowance its group's other cycles support (their χ²
    bound on their own dof), as if it had never run: not smaller."""
    rng = np.random.default_rng(5)
    est, without = NoiseEstimate(), NoiseEstimate()
    for k in range(4):
        c = -0.4 + rng.normal(0, 0.003, 2)
        if k == 1:
            est.add("nominal", c * [1, -8], cycle=k)  # ×4.5-like: the constraint reads +3.2
            continue
        est.add("nominal", c, cycle=k)
        without.add("nominal", c, cycle=k)
    a = est.allowance()
    np.testing.assert_allclose(a[1], without.allowance()[1], rtol=1e-12)
    assert a[1] > 3.0 * est.scatter()[0][1]  # a χ² bound on 2 dof, well above z·σ̂
    assert est.outliers() == [
        {
            "command": "nominal",
            "cycle": 1,
            "row": 1,
            "constraint": 1,
            "value": est.groups["nominal"][1][1],
            "others_mean": pytest.approx(float(np.mean(without.groups["nominal"], axis=0)[1])),
            "t": pytest.approx(est._robust().t[0, 1]),
            "critical": pytest.approx(est._robust().critical[0, 1]),
        }
    ]
    # The command's mean is the others'; the outlier above them, over its limit, counts against it.
    np.testing.assert_allclose(est.mean("nominal")[1], np.mean(without.groups["nominal"], axis=0)[1])
    np.testing.assert_array_equal(est.count("nominal"), [4, 3])
    np.testing.assert_array_equal(est.unsafe_outlier("nominal", a), [False, True])
    np.testing.assert_array_equal(est.clean_rows("nominal"), [True, False, True, True])


def test_a_low_outlier_does_not_count_against_its_command():
    est = NoiseEstimate()
    for k, v in enumerate([-0.40, -0.401, -2.0, -0.399]):
        est.add("a", np.array([v]), cycle=k)
    assert est.outliers()[0]["cycle"] == 2
    assert not est.unsafe_outlier("a", est.allowance()).any()
    assert est.mean("a")[0] == pytest.approx(-0.4)  # the mean without it is the more cautious one


def test_no_exclusion_without_a_scale_or_in_a_group_of_two():
    quantised = NoiseEstimate()
    for v in (-0.5, -0.5, -0.5, -0.45):  # a read-out in 0.05 steps: the others do not scatter
        quantised.add("a", np.array([v]))
    assert quantised.outliers() == []
    tenths = NoiseEstimate()
    for v in (0.1, 0.1, 0.1, 0.2):  # (their mean is not 0.1 to the bit)
        tenths.add("a", np.array([v]))
    assert tenths.outliers() == []
    assert quantised.allowance()[0] > 0
    pair = NoiseEstimate()
    pair.add("a", np.array([-0.5]))
    pair.add("a", np.array([0.5]))
    for v in (-0.3, -0.301, -0.299):
        pair.add("b", np.array([v]))
    assert pair.outliers() == []  # which of the pair is wild cannot be told


def test_a_second_wild_cycle_of_the_same_command_is_a_scatter():
    """At most one cycle per group and constraint is left out (Grubbs' single-outlier test)."""
    g = np.array([[-0.5], [-0.501], [-0.499], [0.5], [0.51], [-0.5]])
    r = robust_scatter([g])
    assert r.excluded[0].sum() <= 1


def test_a_later_scatter_takes_an_early_exclusion_back():
    est = NoiseEstimate()
    for v in (-0.5, -0.5001, -0.4999, -0.45):
        est.add("nominal", np.array([v]))
    assert len(est.outliers()) == 1
    rng = np.random.default_rng(1)
    for key in ("x", "y", "z"):
        for v in rng.normal(-0.3, 0.03, 4):  # the cell's real scatter, measured on other commands
            est.add(key, np.array([v]))
    assert est.outliers() == []


def test_a_genuinely_noisy_constraint_is_excluded_at_the_stated_rate_only():
    """Monte Carlo (seeded): Gaussian groups of four nominal repeats with noisy constraints.
    The chance that a clean group loses a cycle in one constraint is ≤ α (Bonferroni), and
    at the default α no cycle of 1000 runs' constraints is left out beyond that rate."""
    rng = np.random.default_rng(2026)
    m, runs = 10, 1000
    sigma = np.geomspace(1e-4, 0.2, m)  # from a quiet thermal point to a very noisy torque
    flagged_default, flagged_5pct = 0, 0
    for _ in range(runs):
        g = -0.5 + rng.normal(0.0, sigma, (4, m))
        flagged_default += int(robust_scatter([g]).excluded[0].any(axis=0).sum())
        flagged_5pct += int(robust_scatter([g], alpha=0.05).excluded[0].any(axis=0).sum())
    tests = runs * m
    # At 5 %, the rate is measurable: ≤ α, and not far below it (Bonferroni over 4 is nearly exact).
    assert stats.binom.cdf(flagged_5pct, tests, 0.05) < 0.999  # not above α
    assert flagged_5pct > 0.7 * 0.05 * tests
    # At the default 0.1 %: binomial upper tail of α·tests (10 expected at most).
    assert flagged_default <= stats.binom.ppf(0.999, tests, DEFAULT_OUTLIER_ALPHA)


def test_the_pooled_test_holds_its_rate_with_other_groups():
    """Several groups (the incumbent's repeats): each group tested against all the others."""
    rng = np.random.default_rng(99)
    flagged, tests = 0, 0
    for _ in range(400):
        groups = [rng.normal(rng.normal(), 0.01, (n, 4)) for n in (4, 3, 6, 2)]
        r = robust_scatter(groups, alpha=0.05)
        flagged += sum(int(e.any(axis=0).sum()) for e in r.excluded)
        tests += 3 * 4  # the groups of three or more, each of four constraints
    assert flagged <= stats.binom.ppf(0.999, tests, 0.05)


def test_old_checkpoints_load_and_the_new_round_trips():
    old = {
        "z": 3.0,
        "sigma_confidence": 0.95,
        "groups": {"a": [[-0.5, -0.4], [-0.49, -0.41], [-0.51, -0.39]]},
    }
    est = NoiseEstimate.from_dict(old)
    assert est.cycles == {"a": [None, None, None]} and est.outlier_alpha == DEFAULT_OUTLIER_ALPHA
    est.add("a", np.array([0.5, -0.4]), cycle=7)
    assert [(o["cycle"], o["constraint"]) for o in est.outliers()] == [(7, 0)]
    again = NoiseEstimate.from_dict(json.loads(json.dumps(est.to_dict())))
    np.testing.assert_array_equal(again.allowance(), est.allowance())
    assert again.outliers() == est.outliers()


# ----- on the simulated cell: the review's two cases -----------------------------------------
class _OneBadCycle:
    """A simulated cell one of whose cycles reads wrong: every torque ×scale (a unit slip) or one
    sample of J1 at ``scale``× its peak (a glitch); the simulator's truth stays honest."""

    def __init__(self, cell, at, scale, mode):
        self._cell, self.at, self.scale, self.mode, self.n = cell, at, scale, mode, 0

    @property
    def task(self):
        return self._cell.task

    def __getattr__(self, name):
        return getattr(self._cell, name)

    def execute(self, command=None):
        m = self._cell.execute(command)
        k, self.n = self.n, self.n + 1
        if k != self.at or self.mode is None:
            return m
        torque = np.array(m.torque, dtype=float)
        if self.mode == "plain":
            torque *= self.scale
        else:
            torque[100, 0] = self.scale * float(default_rx90().peak_torque[0])
        return dataclasses.replace(m, torque=torque)


@pytest.fixture(scope="module")
def thermal():
    return default_thermal_model()


def _job(thermal, at=2, scale=1.0, mode=None, seed=4, cycles=12):
    """The review's job: bzb after the uniform baseline, 12 cycles, on task simple."""
    task = builtin_task("simple")
    cell = _OneBadCycle(SimulatedCell(task, thermal_model=thermal, seed=seed), at, scale, mode)
    opt = make_optimisation(
        "bzb", cell, make_problem("bzb", task, default_rx90(), thermal), OptimisationConfig(max_cycles=cycles)
    )
    return opt, opt.run()


@pytest.fixture(scope="module")
def honest(thermal):
    return _job(thermal)


@pytest.mark.slow
@pytest.mark.parametrize(("at", "scale", "mode"), [(2, 4.5, "plain"), (2, 1.5, "spike"), (0, 1.5, "spike")])
def test_one_wild_nominal_repeat_costs_neither_the_gain_nor_feasibility(thermal, honest, at, scale, mode):
    _, clean = honest
    opt, res = _job(thermal, at, scale, mode)
    assert res.status is not OptimisationStatus.INFEASIBLE
    assert res.gain > clean.gain - 0.02 and clean.gain > 0.3  # (0.336 honest; 0.0 / infeasible before)
    # The wild cycle is still a violation (it measured over a limit), and it is stated.
    assert opt.reports[at].violation and res.violations >= 1
    out = res.noise_outliers
    assert {o["cycle"] for o in out} == {at} and all(o["nominal"] for o in out)
    assert "peak_torque:swing out" in {o["constraint"] for o in out}
    assert opt.reports[-1].noise_outliers == out
    # The allowances are the honest run's scale, not the outlier's (1.36 before, for the spike).
    assert np.max(res.noise_allowance) < 3 * np.max(clean.noise_allowance)


def test_an_honest_run_leaves_nothing_out(honest):
    opt, res = honest
    assert res.noise_outliers == [] and all(r.noise_outliers == [] for r in opt.reports)


@pytest.mark.slow
def test_a_run_resumed_after_the_wild_repeat_continues_bit_identically(thermal):
    """The checkpoint falls between the wild nominal repeat and the end of the repeats (where the
    modifier is relearnt without it): the resumed run asks, runs and allows the same."""
    from thermopt_core.optimize.problems import BangZeroBangTuning
    from thermopt_core.optimize.run import CellOptimisation

    task = builtin_task("simple")

    def make(n=0):
        cell = _OneBadCycle(SimulatedCell(task, thermal_model=thermal, seed=4), 2, 4.5, "plain")
        cell.n = n
        return cell, BangZeroBangTuning(task, default_rx90(), thermal)

    cell, problem = make()
    a = CellOptimisation(cell, problem, OptimisationConfig(max_cycles=40))
    for _ in range(3):
        a.step()
    assert a._nominal_left == 1
    cp = json.loads(json.dumps(a.checkpoint()))
    after_a = [a.step() for _ in range(8)]
    cell_b, problem_b = make(3)
    b = CellOptimisation.resume(cell_b, problem_b, cp)
    after_b = [b.step() for _ in range(8)]
    for ra, rb in zip(after_a, after_b, strict=True):
        assert ra.x == rb.x and ra.constraints == rb.constraints and ra.noise_allowance == rb.noise_allowance
        assert ra.noise_outliers == rb.noise_outliers
    assert after_b[-1].noise_outliers and {o["cycle"] for o in after_b[-1].noise_outliers} == {2}
    assert a.modifier.state() == b.modifier.state()
