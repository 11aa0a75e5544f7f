"""The targeted identification design (thermal/design.py): where its runs are, and its closed forms."""

import numpy as np
import pytest

from thermopt_core.robot import Payload
from thermopt_core.thermal.design import choose_pause_fraction, paused_load, plan_campaign
from thermopt_core.thermal.experiments import ExcitationTrajectory, cycle_load
from thermopt_core.thermal.identification import identify


def test_plan_gives_every_point_targeted_runs_after_a_cool_pilot():
    plan = plan_campaign(100, 6, (0.03, 0.9), (0.0, 0.8), 0.3, 2, 0.4, np.random.default_rng(0))
    assert plan.n_stages == 3 and np.sum(plan.stage == 0) == 30
    assert np.all(plan.focus[:30] == -1)
    np.testing.assert_array_equal(np.bincount(plan.focus[30:]), [12, 12, 12, 12, 11, 11])
    assert np.all(plan.speed_range[:30, :, 1] <= 0.36 + 1e-12) and np.all(plan.pause_range[:30, 0] >= 0.4)
    t = plan.target_fraction[30:]
    assert np.all((t >= 0.4) & (t <= 1)) and np.mean(t > 0.8) > 0.5  # dense near T_max
    assert plan_campaign(12, 6, (0.03, 0.9), (0.0, 0.8), 0.3, 2, 0.4, np.random.default_rng(0)) is None


def test_campaign_runs_reach_the_limit_at_every_reachable_point_without_running_away(campaign):
    assert campaign.dataset.metadata["design"] == "targeted"
    hottest = campaign.t_true_c.max(axis=0)
    # J2/J3 cannot reach 80 °C under 95 % of their peak torques (docs/thermal.md §2); the others get there.
    for i in (0, 3, 4, 5):
        assert np.sum(np.abs(campaign.t_true_c[:, i] - 80.0) <= 5.0) >= 3, i
    assert np.all(hottest <= 80.0 + 15.0)
    assert identify(campaign.dataset).sigma_k[0] <= 2.0


def test_paused_load_is_the_sampled_cycle_with_that_pause(hardware_robot):
    traj = ExcitationTrajectory(
        np.array([0.2, -1.2, 0.5, 0.1, 0.3, 0.0]),
        np.full(6, 1.0),
        np.array([1, 2, 1, 2, 1, 3]),
        np.zeros(6),
        3.0,
        0.0,
        Payload(4.0, com=(0.05, 0.0, 0.05)),
        22.0,
    )
    robot = hardware_robot.with_payload(traj.payload)
    motion = cycle_load(robot, traj)
    z = np.zeros((1, 6))
    hold = robot.inverse_dynamics(traj.center[None], z, z)[0]
    mixed = paused_load(motion, hold, 2.0)
    sampled = cycle_load(robot, ExcitationTrajectory(**{**traj.__dict__, "pause_s": 2.0}))
    np.testing.assert_allclose(mixed.mean_sq_torque, sampled.mean_sq_torque, rtol=2e-3)
    np.testing.assert_allclose(mixed.mean_sq_velocity, sampled.mean_sq_velocity, rtol=2e-3)
    assert mixed.duration == pytest.approx(5.0)


def test_chosen_pause_puts_the_focus_point_on_its_target_or_the_cap(campaign, hardware_robot):
    model = identify(campaign.dataset, t_max_c=1e3, t_amb_c=0.0).model
    motion = campaign.loads[40]
    hold = 0.5 * np.sqrt(motion.mean_sq_torque)  # holding costs less than moving: h > 0
    rise0 = model.rise(motion.mean_sq_torque, motion.mean_sq_velocity)
    f = int(np.argmax(rise0))
    rest = model.rise(hold**2, np.zeros(6))[f]
    for target in (rest + 0.3 * (rise0[f] - rest), rest + 0.8 * (rise0[f] - rest)):
        p = choose_pause_fraction(model, motion, hold, f, target, 1e3, 0.99)
        load = paused_load(motion, hold, p / (1 - p) * motion.duration)
        assert model.rise(load.mean_sq_torque, load.mean_sq_velocity)[f] == pytest.approx(target, rel=1e-9)
    cap = model.rise(hold**2, np.zeros(6)).max() + 0.5 * (rise0.max() - rest)
    p = choose_pause_fraction(model, motion, hold, f, rise0[f], cap, 0.99)
    load = paused_load(motion, hold, p / (1 - p) * motion.duration)
    assert model.rise(load.mean_sq_torque, load.mean_sq_velocity).max() <= cap + 1e-9
    assert choose_pause_fraction(model, motion, hold, f, 2 * rise0[f], 1e3, 0.99) == 0.0
