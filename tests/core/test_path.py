import math

import numpy as np
import pinocchio as pin
import pytest

from thermopt_core.path import JointLimitError, LinearPath, ViaPointPath, check_path_limits, path_coefficients


def _random_time_law(rng, n):
    """λ̇, λ̈ of an arbitrary smooth time law sampled on n points."""
    return rng.uniform(0.1, 3.0, n), rng.normal(0, 5.0, n)


@pytest.fixture
def via_path():
    pts = np.array(
        [
            [-1.0, -0.3, -1.2, 0.2, 0.4, -0.5],
            [0.0, 0.2, -0.6, 1.0, -0.3, 0.8],
            [1.2, -0.1, -1.5, -0.4, 0.9, 1.5],
        ]
    )
    return ViaPointPath(pts)


def test_linear_path_derivatives():
    p = LinearPath(np.zeros(6), np.arange(6.0))
    s = p.sample(np.linspace(0, 1, 5))
    np.testing.assert_allclose(s.q[-1], np.arange(6.0))
    np.testing.assert_allclose(s.dq, np.tile(np.arange(6.0), (5, 1)))
    assert not s.ddq.any()


def test_via_point_path_interpolates_and_is_c2(via_path):
    np.testing.assert_allclose(via_path.sample(via_path.knots).q, via_path._points, atol=1e-12)
    lam = np.linspace(0.01, 0.99, 201)
    h = 1e-5
    s, sp, sm = via_path.sample(lam), via_path.sample(lam + h), via_path.sample(lam - h)
    np.testing.assert_allclose(s.dq, (sp.q - sm.q) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s.ddq, (sp.dq - sm.dq) / (2 * h), atol=1e-5)
    # C² across the interior knot
    k = via_path.knots[1]
    a, b = via_path.sample(k - 1e-9), via_path.sample(k + 1e-9)
    np.testing.assert_allclose(a.ddq, b.ddq, atol=1e-6)


def test_two_via_points_give_the_straight_segment():
    a, b = np.zeros(6), np.linspace(-1, 1, 6)
    lam = np.linspace(0, 1, 11)
    np.testing.assert_allclose(
        ViaPointPath(np.vstack([a, b])).sample(lam).q, LinearPath(a, b).sample(lam).q, atol=1e-12
    )


def test_via_point_extrema_are_exact(via_path):
    lo, hi = via_path.joint_extrema()
    dense = via_path.sample(np.linspace(0, 1, 200001)).q
    np.testing.assert_allclose(lo, dense.min(axis=0), atol=1e-9)
    np.testing.assert_allclose(hi, dense.max(axis=0), atol=1e-9)


@pytest.mark.parametrize("n_via", [1, 3, 30])
def test_derivative_maxima_are_exact(n_via):
    """max |Q'| and |Q''| by the pieces' roots, against 400,001 samples and the knots (|Q''| is
    piecewise linear: it peaks at a knot; a 30-via path has narrow peaks between 201 samples)."""
    rng = np.random.default_rng(300 + n_via)
    path = ViaPointPath(rng.uniform(-1.5, 1.5, (n_via + 2, 6)))
    d1, d2 = path.derivative_maxima()
    dense = path.sample(np.union1d(np.linspace(0, 1, 400001), path.knots))
    sampled = np.abs(dense.dq).max(axis=0)  # misses a quadratic peak by O(step²): below, barely
    assert np.all(d1 >= sampled * (1 - 1e-12)) and np.all(d1 <= sampled * (1 + 1e-7))
    np.testing.assert_allclose(d2, np.abs(dense.ddq).max(axis=0), rtol=1e-12)
    line = LinearPath(np.zeros(6), np.arange(6.0))
    np.testing.assert_array_equal(line.derivative_maxima()[0], np.arange(6.0))


def test_path_outside_limits_is_refused_naming_the_joint(rx90):
    q0 = np.zeros(6)
    q1 = np.array([0, 0, 0, 0, 0, 0.0])
    q1[2] = math.radians(150)
    with pytest.raises(JointLimitError, match="joint_3"):
        check_path_limits(rx90, LinearPath(q0, q1))
    # A spline whose end points are inside but which overshoots between them.
    pts = np.zeros((3, 6))
    pts[:, 0] = [-2.5, 2.7, 2.0]
    path = ViaPointPath(pts)
    assert path.joint_extrema()[1][0] > rx90.upper[0]
    with pytest.raises(JointLimitError, match="joint_1"):
        check_path_limits(rx90, path, "motion 3")
    check_path_limits(rx90, LinearPath(np.zeros(6), np.full(6, 0.5)))


def test_a_pose_a_hair_outside_its_range_states_by_how_much(rx90):
    """Review 17: a pose 0.01° over joint 5's limit read "reaches 2.0946 rad (120.0°), outside its
    range [..., 120.0°]", the excess lost to rounding."""
    q = np.zeros(6)
    q[4] = rx90.upper[4] + math.radians(0.01)
    with pytest.raises(JointLimitError, match=r"0\.000175 rad \(0\.01°\) outside its range"):
        rx90.check_configuration(q)
    q[4] = rx90.lower[4] - 0.5
    with pytest.raises(JointLimitError, match=r"0\.5 rad \(28\.6°\) outside"):
        rx90.check_configuration(q)


def test_duplicate_via_points_are_refused():
    with pytest.raises(ValueError, match="coincide"):
        ViaPointPath(np.zeros((2, 6)))


@pytest.mark.parametrize("kind", ["linear", "via"])
def test_coefficients_rebuild_rnea_plus_friction(rx90, rng, via_path, kind):
    path = (
        via_path
        if kind == "via"
        else LinearPath(
            np.array([-2.26, 0.3, -1.2, 0.5, 0.2, -1.0]), np.array([2.26, -0.4, -0.3, -0.7, 1.0, 2.0])
        )
    )
    lam = np.sort(rng.uniform(0, 1, 60))
    coef = path_coefficients(rx90, path, lam)
    for _ in range(5):
        ld, ldd = _random_time_law(rng, lam.size)
        tau = coef.torque(ld, ldd)
        qd = coef.joint_velocity(ld)
        qdd = coef.joint_acceleration(ld, ldd)
        d = rx90.model.createData()
        for i in range(lam.size):
            ref = pin.rnea(rx90.model, d, coef.q[i], qd[i], qdd[i])
            ref = ref + rx90.viscous * qd[i] + rx90.coulomb * np.sign(qd[i])
            rel = np.abs(tau[i] - ref).max() / np.abs(ref).max()
            assert rel <= 1e-9


def test_coefficients_follow_the_payload(rx90):
    from thermopt_core.robot import Payload

    path = LinearPath(np.array([0, -1.4, 0.1, 0, 0.3, 0]), np.array([1.0, -1.2, 0.3, 0.2, 0.1, 0.4]))
    lam = np.linspace(0, 1, 20)
    c0 = path_coefficients(rx90, path, lam)
    c6 = path_coefficients(rx90.with_payload(Payload.point_mass(6.0)), path, lam)
    assert np.all(np.abs(c6.g[:, 1]) > np.abs(c0.g[:, 1]))
