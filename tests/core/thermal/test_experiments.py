import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from thermopt_core.robot import Payload
from thermopt_core.thermal.experiments import (
    ExcitationTrajectory,
    ExperimentSettings,
    design_excitations,
    latin_hypercube,
    run_experiments,
    velocity_shape,
)


def test_trajectories_respect_ranges_speeds_and_peak_torques(campaign, hardware_robot):
    s = campaign.settings
    for traj in campaign.trajectories:
        robot = hardware_robot.with_payload(traj.payload)
        t, q, qd, qdd = traj.sample(s.dt)
        robot.check_configuration(q)
        assert np.all(np.abs(qd) <= s.speed_fraction[1] * robot.velocity_limit + 1e-9)
        assert np.all(np.abs(robot.inverse_dynamics(q, qd, qdd)) <= s.torque_margin * robot.peak_torque)
        assert np.max(np.diff(t)) <= s.dt + 1e-12


def test_trajectories_are_cyclic_and_consistent(campaign):
    for traj in campaign.trajectories[:10]:
        t, q, qd, qdd = traj.sample(0.001)
        np.testing.assert_allclose(q[0], q[-1], atol=1e-6)
        np.testing.assert_allclose(q[0], traj.center, atol=1e-12)
        np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
        # Within the motion q is the integral of q̇, and q̈ the derivative of q̇ away from the zeros of
        # sin φ (there q̈ of a peaky stroke has a cusp, and it steps to 0 when the pause begins).
        m = t <= traj.motion_s
        stroke = np.abs(q - q[0]).max()
        np.testing.assert_allclose(
            cumulative_trapezoid(qd[m], t[m], axis=0), q[m][1:] - q[0], atol=1e-4 * stroke
        )
        phi = 2 * np.pi * traj.harmonics * t[:, None] / traj.motion_s
        smooth = (np.abs(np.sin(phi)) > 0.05) & (t[:, None] < traj.motion_s - 0.01)
        dqd = np.gradient(qd, t, axis=0)
        assert np.all(np.abs(dqd - qdd)[smooth] <= 5e-3 * np.abs(qdd).max() + 1e-9)


def test_velocity_shapes_have_unit_peak_and_odd_symmetry():
    phi = np.linspace(0, 2 * np.pi, 2001)
    for s in (-1.0, -0.4, 0.0, 0.3, 1.0):
        f, df = velocity_shape(phi, s)
        assert f[500] == pytest.approx(1.0)  # φ = π/2
        np.testing.assert_allclose(f, -f[::-1], atol=1e-12)
        smooth = np.abs(np.sin(phi)) > 0.05  # df has a cusp at the zeros of sin φ for peaky shapes
        np.testing.assert_allclose(np.gradient(f, phi)[smooth], df[smooth], atol=2e-3 * np.abs(df).max())
    f0, _ = velocity_shape(phi, 0.0)
    np.testing.assert_allclose(f0, np.sin(phi), atol=1e-12)


def test_design_spreads_currents_and_velocities(campaign):
    ds = campaign.dataset
    i2, v2 = ds.mean_sq_torque, ds.mean_sq_velocity
    for j in range(3):
        assert v2[:, j].max() / v2[:, j].min() > 100
        assert i2[:, j].max() / i2[:, j].min() > 10
        assert abs(np.corrcoef(i2[:, j], v2[:, j])[0, 1]) < 0.6
    payloads = sorted({tr.payload.mass for tr in campaign.trajectories})
    assert payloads == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert np.all((ds.t_amb_c >= 20) & (ds.t_amb_c <= 25))
    assert np.all(ds.duration_s == 6 * 3600)


def test_latin_hypercube_is_stratified():
    u = latin_hypercube(50, 4, np.random.default_rng(0))
    for d in range(4):
        assert sorted(np.floor(u[:, d] * 50).astype(int)) == list(range(50))


def test_campaign_is_reproducible_and_seeded(hardware_robot, campaign):
    small = ExperimentSettings(n_runs=6, seed=5)
    a = run_experiments(small, robot=hardware_robot)
    b = run_experiments(small, robot=hardware_robot)
    c = run_experiments(ExperimentSettings(n_runs=6, seed=6), robot=hardware_robot)
    np.testing.assert_array_equal(a.dataset.t_meas_c, b.dataset.t_meas_c)
    assert not np.allclose(a.dataset.mean_sq_torque, c.dataset.mean_sq_torque)
    # The sensor adds noise of about its σ to the plant's temperatures.
    noise = campaign.dataset.t_meas_c - campaign.t_true_c
    assert 0.25 < noise.std() < 0.35


def test_bad_settings_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="runs"):
        ExperimentSettings(n_runs=0)
    with pytest.raises(ValueError, match="speed_fraction"):
        ExperimentSettings(speed_fraction=(0.1, 1.2))
    with pytest.raises(ValueError, match="noise_k"):
        ExperimentSettings(noise_k=-1.0)


def test_excursion_matches_the_sampled_motion(hardware_robot):
    traj = ExcitationTrajectory(
        np.zeros(6),
        np.full(6, 0.5),
        np.array([1, 2, 3, 1, 2, 3]),
        np.linspace(-1, 1, 6),
        3.0,
        0.5,
        Payload(),
        22.0,
    )
    _, q, _, _ = traj.sample(0.0005)
    np.testing.assert_allclose(np.abs(q).max(axis=0), traj.excursion, rtol=1e-4)
    assert (
        design_excitations(hardware_robot, ExperimentSettings(n_runs=3), np.random.default_rng(0))[0].cycle_s
        > 2
    )
