import math

import numpy as np
import pinocchio as pin
import pytest

from thermopt_core.robot import (
    DEFAULT_URDF,
    FLAT_CONFIGURATION,
    JointLimitError,
    Payload,
    RobotModel,
    render_urdf,
)

FLAT = FLAT_CONFIGURATION


def test_shipped_urdf_is_the_rendered_parameters():
    assert DEFAULT_URDF.read_text() == render_urdf()


def test_urdf_loads_with_six_joints_and_documented_limits(rx90):
    assert rx90.n_joints == 6
    assert rx90.joint_names == tuple(f"joint_{i}" for i in range(1, 7))
    deg = np.degrees
    np.testing.assert_allclose(deg(rx90.lower), [-160, -137.5, -142.5, -270, -105, -270])
    np.testing.assert_allclose(deg(rx90.upper), [160, 137.5, 142.5, 270, 120, 270])
    np.testing.assert_allclose(deg(rx90.velocity_limit), [236, 200, 286, 401, 320, 580])
    np.testing.assert_allclose(rx90.peak_torque, [320, 250, 120, 35, 30, 12])
    np.testing.assert_allclose(rx90.gear_ratio, [90, 100, 75, 50, 65, 36])
    np.testing.assert_allclose(rx90.armature, [1.2, 1.2, 0.35, 0.08, 0.10, 0.03])
    np.testing.assert_allclose(rx90.viscous, [16, 11, 4.0, 1.7, 2.8, 1.0])
    np.testing.assert_allclose(rx90.coulomb, [14, 16, 12, 3.7, 4.5, 0.45])


def test_khalil_kinematics_match_the_sheet(rx90):
    # q = 0 is the controller's zero, the arm vertical ("candle"): flange 1.405 m above the floor.
    np.testing.assert_allclose(
        rx90.flange_position(np.zeros(6)), [0, 0, 0.42 + 0.45 + 0.45 + 0.085], atol=1e-12
    )
    # Khalil's θ = 0 (θ = q + offset): upper arm along x0, forearm vertical.
    np.testing.assert_allclose(
        rx90.flange_position(np.array([0, -np.pi / 2, np.pi / 2, 0, 0, 0])), [0.45, 0, 0.955], atol=1e-12
    )
    # q2 = -π/2 leans the arm forward, stretched: flange 0.985 m from the J1 axis at shoulder height.
    np.testing.assert_allclose(rx90.flange_position(FLAT), [0.985, 0, 0.42], atol=1e-12)


def test_gravity_on_joint_1_is_zero_everywhere(rx90, rng):
    lo, hi = rx90.lower, rx90.upper
    q = rng.uniform(lo, hi, size=(500, 6))
    g = rx90.gravity(q)
    assert np.abs(g[:, 0]).max() < 1e-9
    assert np.abs(g[:, 1]).max() > 10  # and it is not zero on joint 2


def test_flat_configuration_maximises_joint_1_inertia(rx90, rng):
    q = rng.uniform(rx90.lower, rx90.upper, size=(300, 6))
    m11 = np.array([rx90.mass_matrix(qi)[0, 0] for qi in q])
    flat = rx90.mass_matrix(FLAT)[0, 0]
    assert flat > m11.max()


def test_six_kg_payload_adds_the_expected_gravity_torque(rx90, rng):
    loaded = rx90.with_payload(Payload.point_mass(6.0, offset=0.05))
    # Stretched arm: the part is 0.985 + 0.05 m from J2, 0.45 + 0.085 + 0.05 m from J3.
    dg = loaded.gravity(FLAT)[0] - rx90.gravity(FLAT)[0]  # (1, 6) -> (6,)
    np.testing.assert_allclose(dg[1], 6 * 9.81 * 1.035, rtol=1e-12)
    np.testing.assert_allclose(dg[2], 6 * 9.81 * 0.585, rtol=1e-12)
    # Anywhere: the extra torque is J(q)ᵀ of the part's weight, computed from its position.
    for qi in rng.uniform(rx90.lower, rx90.upper, size=(20, 6)):
        m, d = loaded.model, loaded.model.createData()
        pin.computeJointJacobians(m, d, qi)
        pin.framesForwardKinematics(m, d, qi)
        part = pin.SE3(np.eye(3), np.array([0, 0, 0.05]))
        fid = m.getFrameId("flange")
        jac = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        # Jacobian of a point 0.05 m along the flange z: shift the linear part.
        r = d.oMf[fid].rotation @ part.translation
        jp = jac[:3] - np.cross(r, jac[3:].T).T
        expected = jp.T @ np.array([0, 0, 6 * 9.81])
        got = loaded.gravity(qi)[0] - rx90.gravity(qi)[0]
        np.testing.assert_allclose(got, expected, atol=1e-9)
    assert loaded.payload.mass == 6.0 and rx90.payload.mass == 0.0


def test_payload_replaces_rather_than_accumulates(rx90):
    a = rx90.with_payload(Payload.point_mass(6.0)).with_payload(Payload.point_mass(2.0))
    b = rx90.with_payload(Payload.point_mass(2.0))
    np.testing.assert_allclose(a.gravity(FLAT), b.gravity(FLAT))


def test_inverse_dynamics_is_rnea_plus_friction(rx90, rng):
    q = rng.uniform(rx90.lower, rx90.upper, size=(10, 6))
    qd, qdd = rng.normal(size=(10, 6)), rng.normal(size=(10, 6))
    tau = rx90.inverse_dynamics(q, qd, qdd)
    d = rx90.model.createData()
    for i in range(10):
        m = pin.crba(rx90.model, d, q[i])
        m = np.triu(m) + np.triu(m, 1).T
        nle = pin.nonLinearEffects(rx90.model, d, q[i], qd[i])
        ref = m @ qdd[i] + nle + rx90.viscous * qd[i] + rx90.coulomb * np.sign(qd[i])
        np.testing.assert_allclose(tau[i], ref, rtol=1e-10, atol=1e-10)


def test_out_of_range_configuration_names_the_joint(rx90):
    q = np.zeros(6)
    q[4] = math.radians(121)
    with pytest.raises(JointLimitError, match="joint_5"):
        rx90.check_configuration(q)


@pytest.mark.parametrize("bad", [-1.0, float("nan")])
def test_payload_refuses_bad_mass(bad):
    with pytest.raises(ValueError, match="payload.mass"):
        Payload(mass=bad)


def test_load_from_path_string():
    r = RobotModel.load(str(DEFAULT_URDF))
    assert r.n_joints == 6
