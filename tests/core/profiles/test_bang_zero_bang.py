import numpy as np
import pytest

from thermopt_core.path import ViaPointPath
from thermopt_core.profiles import MotionDescriptor, TrapezoidalTimeLaw, bang_zero_bang, nominal_acceleration


def test_trapezoid_reaches_one_at_rest():
    law = TrapezoidalTimeLaw(2.0, 0.8, 4.0)
    lam, ld, ldd = law.evaluate(np.array([0.0, law.duration]))
    np.testing.assert_allclose(lam, [0, 1], atol=1e-15)
    np.testing.assert_allclose(ld, [0, 0], atol=1e-15)
    t = np.linspace(0, law.duration, 20001)
    lam, ld, _ = law.evaluate(t)
    # λ̇ integrates to λ (trapezoid of a piecewise-linear λ̇ is exact up to the kinks)
    np.testing.assert_allclose(np.trapezoid(ld, t), 1.0, atol=1e-7)
    assert not law.triangular and ld.max() == pytest.approx(0.8)


def test_triangular_when_cruise_vanishes():
    law = TrapezoidalTimeLaw(1.0, 10.0, 1.0)
    assert law.triangular
    assert law.duration == pytest.approx(2.0)  # a = d = 1: t = 2·sqrt(1/a)
    assert law.evaluate(np.array([1.0]))[0][0] == pytest.approx(0.5)


def test_scaled_law_is_slower_by_k():
    law = TrapezoidalTimeLaw(2.0, 0.8, 4.0)
    slow = law.scaled(2.5)
    assert slow.duration == pytest.approx(2.5 * law.duration)
    t = np.linspace(0, law.duration, 7)
    np.testing.assert_allclose(slow.evaluate(2.5 * t)[0], law.evaluate(t)[0], atol=1e-14)


@pytest.mark.parametrize(
    "desc", [MotionDescriptor(), MotionDescriptor(50, 30, 80), MotionDescriptor(200, 100, 150)]
)
def test_no_joint_exceeds_its_scaled_limits(rx90, six_dof_path, desc):
    prof = bang_zero_bang(rx90, six_dof_path, desc)
    s = prof.sample_grid(1e-3)
    vmax = rx90.velocity_limit * desc.vel / 100
    amax = nominal_acceleration(rx90) * max(desc.accel, desc.decel) / 100
    assert np.all(np.abs(s.qd) <= vmax * (1 + 1e-12))
    assert np.all(np.abs(s.qdd) <= amax * (1 + 1e-12))
    # and one joint is at its limit: the motion is as fast as the descriptor allows
    assert np.max(np.abs(s.qd) / vmax) > 0.999 or np.max(np.abs(s.qdd) / amax) > 0.999
    np.testing.assert_allclose(s.q[-1], six_dof_path.end, atol=1e-12)


def test_curved_path_respects_limits(rx90):
    path = ViaPointPath(
        np.array(
            [[-1.0, 0.2, -1.5, 0, 0.3, 0], [0.0, -0.3, -1.0, 0.8, 0.9, 1.0], [1.0, 0.1, -1.4, 0, 0.2, 2.0]]
        )
    )
    prof = bang_zero_bang(rx90, path)
    s = prof.sample_grid(1e-3)
    assert np.all(np.abs(s.qd) <= rx90.velocity_limit * (1 + 1e-9))
    assert np.all(np.abs(s.qdd) <= nominal_acceleration(rx90) * (1 + 1e-9))


def test_a_many_via_path_keeps_the_velocity_ratio_under_vel(rx90):
    """peak |q̇_j| / v_max_j ≤ vel / 100 on a 30-via path, to rounding (it was +1.8 % with the
    path's slopes taken from 201 samples; the uniform baseline's vel cap relies on it)."""
    rng = np.random.default_rng(36)
    lo, hi = rx90.model.lowerPositionLimit, rx90.model.upperPositionLimit
    path = ViaPointPath(rng.uniform(0.5 * lo, 0.5 * hi, (32, 6)))
    desc = MotionDescriptor(100, 10, 100)
    s = bang_zero_bang(rx90, path, desc).sample_grid(1e-3)
    ratio = np.max(np.abs(s.qd) / rx90.velocity_limit)
    assert 0.0999 < ratio <= 0.10 * (1 + 1e-9), ratio


@pytest.mark.parametrize("field, value", [("accel", 0.0), ("vel", 120.0), ("decel", float("nan"))])
def test_descriptor_refuses_bad_percentages(field, value):
    with pytest.raises(ValueError, match=field):
        MotionDescriptor(**{field: value})
