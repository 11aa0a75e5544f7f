"""The band's coverage: the plant's TRUE stabilised temperature of new near-T_max cycles ≤ predict_upper at
about the stated confidence, Monte Carlo over identification seeds (docs/thermal.md §4)."""

import numpy as np
import pytest

from thermopt_core.thermal.coverage import check_band
from thermopt_core.thermal.defaults import default_plant
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify


def test_band_covers_the_truth_of_near_limit_cycles_on_one_campaign(campaign, hardware_robot):
    model = identify(campaign.dataset, t_max_c=80.0).model
    check = check_band(model, default_plant(hardware_robot), 0.95, n_cycles=40, seed=1, robot=hardware_robot)
    assert check.z.size >= 20  # most random cycles can be paused down to the limit
    assert np.all(np.abs(check.predicted_c - 80.0) <= 5.0 + 1e-9)
    # 95 % one-sided; with ~30 cycles the binomial 1 % quantile of a right band is ≥ 0.83.
    assert check.coverage >= 0.83, check.coverage
    # The σ is the right scale: the standardised errors are neither all tiny nor heavy-tailed.
    assert 0.5 <= check.z.std() <= 1.6 and abs(check.z.mean()) <= 1.0
    # Confidence 0 is the point estimate, and a point estimate is right about half of the time only.
    point = check_band(model, default_plant(hardware_robot), 0.0, n_cycles=40, seed=1, robot=hardware_robot)
    np.testing.assert_array_equal(point.upper_c, point.predicted_c)
    assert point.coverage < check.coverage


@pytest.mark.slow
def test_band_coverage_monte_carlo_over_identification_seeds(hardware_robot):
    """10 identification campaigns (seeds incl. 7 and 2006) × 60 random near-limit cycles each."""
    plant = default_plant(hardware_robot)
    hits, z, heights, plain_heights = [], [], [], []
    for seed in (7, 2006, 0, 1, 2, 3, 4, 5, 8, 9):
        ds = run_experiments(
            ExperimentSettings(n_runs=100, seed=seed), plant=plant, robot=hardware_robot
        ).dataset
        report = identify(ds, seed=seed, t_max_c=80.0)
        assert report.sigma_k[0] <= 2.0, (seed, report.sigma_k)
        check = check_band(report.model, plant, 0.95, n_cycles=60, seed=10_000 + seed, robot=hardware_robot)
        hits.append(check.true_c <= check.upper_c)
        z.append(check.z)
        heights.extend(check.upper_c - check.predicted_c)
        plain_heights.extend(report.model.quantile_factor(0.95)[check.point] * check.std_k)
    rate = np.mean(np.concatenate(hits))
    z = np.concatenate(z)
    # ≈ 430 cycles: the binomial σ at 0.95 is 1 %: the band is not optimistic.
    assert rate >= 0.93, rate
    # The plain σ is the right scale of eq. 1's error (z uses it, not the discrepancy term).
    assert 0.75 <= z.std() <= 1.25, z.std()
    # With the discrepancy term (check_band passes the cycles' mean |q̇|) the bound is not simply wider:
    # its mean height over the prediction is below the plain band's k·σ.
    assert np.mean(heights) < np.mean(plain_heights), (np.mean(heights), np.mean(plain_heights))
