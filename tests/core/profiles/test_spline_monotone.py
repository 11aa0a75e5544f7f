"""The time law never runs back along the path: λ̇ ≥ 0 between the check points too, and a profile's
samples at its rest ends are continuous with the motion (a hostile review found a thermally bound
wrist move whose law ran back at its end by λ̇ = −0.125, past the joint's range, as `optimal`)."""

import numpy as np
import pytest

from thermopt_core.errors import InvalidInput
from thermopt_core.path import LinearPath
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.profiles.base import TimeLaw
from thermopt_core.profiles.spline import SplineTimeLaw, lambda_dot_minima
from thermopt_core.robot import JointLimitError, Payload, default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

# J5 alone up to its upper limit with a 5.49 kg part, the thermal budget binding (review seed 15151)
_START = [-1.5657254063133264, -0.14959374368041645, -0.7001451002013183, 1.1485021688777657]
WRIST_MOVE = np.array(
    [_START + [1.1763941652544117, 0.1393789496487328], _START + [2.0943951023931953, 0.1393789496487328]]
)
WRIST_RESOURCE = np.array(
    [-9.090668407904205, -8.825890752821605, -8.09410031428402, -6.7499320627143025]
    + [23.152038698892326, 0.3227773228637396]
)


def test_the_least_rate_of_each_piece_is_exact():
    rng = np.random.default_rng(5)
    knots = np.linspace(0.0, 1.0, 12)
    for _ in range(20):
        h = rng.uniform(0.01, 0.3, 11)
        h[-1] *= rng.uniform(1, 8)  # a long last piece: the law overshoots and comes back
        law = SplineTimeLaw(knots, h)
        tau, least = lambda_dot_minima(knots, h)
        for i in range(h.size):
            t = law.times[i] + h[i] * np.linspace(0, 1, 20001)
            fine = law.evaluate(t)[1].min()
            if np.isfinite(least[i]):
                assert least[i] == pytest.approx(fine, abs=1e-6 * np.abs(law.evaluate(t)[1]).max())
            else:  # no interior minimum: λ̇ is least at the piece's ends
                assert fine >= min(law.evaluate(t[[0, -1]])[1]) - 1e-12


@pytest.mark.parametrize("knots", [15, 30])
def test_a_thermally_bound_move_to_a_joint_limit_does_not_run_back(knots):
    robot = default_rx90().with_payload(Payload(mass=5.49, com=(0.0, 0.0, 0.05)))
    path = LinearPath(WRIST_MOVE[0], WRIST_MOVE[1])
    res = spline_optimum(robot, path, default_thermal_model(), WRIST_RESOURCE, SplineOptions(knots=knots))
    law = res.profile.time_law
    t = np.linspace(0.0, law.duration, 400_001)
    lam, ld, _ = law.evaluate(t)
    least = min(ld.min(), lambda_dot_minima(law.knots, law.h)[1].min())
    assert res.status.value == "optimal"
    assert -least * law.duration <= 1e-6  # λ̇ ≥ 0 to the dense check's tolerance
    assert lam.max() <= 1.0 + 1e-9  # so the joint stays inside its range
    assert res.info["dense_check"]["monotone"] <= 1e-6


def test_samples_at_the_rest_ends_are_continuous_with_the_motion():
    """At t = 0 and t_f λ̇ is 0 up to rounding; the Coulomb term keeps the motion's sign there
    instead of a rounding sign (a false torque above the peak at t_f before)."""
    robot, thermal = default_rx90(), default_thermal_model()
    path = LinearPath(np.array([0.1, -0.5, 0.3, 0.2, 0.4, -0.1]), np.array([1.2, 0.4, -0.6, 1.1, 1.3, 0.8]))
    prof = spline_optimum(robot, path, thermal).profile
    t_f = prof.duration
    s = prof.sample(np.array([0.0, 1e-7, t_f - 1e-7, t_f]))
    scale = robot.peak_torque
    assert np.all(np.abs(s.torque[0] - s.torque[1]) / scale < 1e-4)
    assert np.all(np.abs(s.torque[3] - s.torque[2]) / scale < 1e-4)
    assert np.all(np.abs(s.qd[[0, 3]]) < 1e-9)


def test_inputs_are_checked_where_they_enter():
    robot, thermal = default_rx90(), default_thermal_model()
    q0 = np.array([0.1, -0.5, 0.3, 0.2, 0.4, -0.1])
    path = LinearPath(q0, q0 + 0.5)
    with pytest.raises(InvalidInput, match="path: 5 joint values"):
        spline_optimum(robot, LinearPath(q0[:5], q0[:5] + 0.5), thermal)
    with pytest.raises(JointLimitError, match="joint_5"):
        spline_optimum(robot, LinearPath(q0, q0 + np.array([0, 0, 0, 0, 3.0, 0])), thermal)
    with pytest.raises(InvalidInput, match="resource: every value must be a finite"):
        spline_optimum(robot, path, thermal, np.full(6, np.nan))
    with pytest.raises(InvalidInput, match="options: a SplineOptions, got dict"):
        spline_optimum(robot, path, thermal, None, {"knots": 30})
    with pytest.raises(InvalidInput, match="resource: numbers"):
        spline_optimum(robot, path, thermal, ["a"] * 6)
    with pytest.raises(InvalidInput, match="nothing bounds the duration"):
        spline_optimum(robot, path, None, None, SplineOptions(velocity_limits=False, torque_limits=False))
    for bad, field in (
        ({"knots": 30.5}, "knots"),
        ({"knots": "30"}, "knots"),
        ({"limit_margin": -0.5}, "limit_margin"),
        ({"verify_dt": -1.0}, "verify_dt"),
        ({"max_iter": 0}, "max_iter"),
        ({"limit_margin": "0.1"}, "limit_margin: a number"),
        ({"coefficient_grid": 4.5}, "coefficient_grid: a whole number"),
        ({"gauss_points": 2.5}, "gauss_points: a whole number"),
    ):
        with pytest.raises(InvalidInput, match=field):
            SplineOptions(**bad)


def test_a_dip_the_dense_check_accepts_is_sampled_as_rest():
    """The law may end within the dense check's tolerance of running back (−λ̇·t_f ≤ 1e-6, in the
    last 0.05 % of t_f at 120 knots here): its samples keep the motion's direction, so the
    Coulomb term and the heat integrated from them are the model's (4.9e-4 of the budget over
    it before, with the sign flipped there)."""
    robot = default_rx90().with_payload(Payload(mass=5.49, com=(0.0, 0.0, 0.05)))
    path = LinearPath(WRIST_MOVE[0], WRIST_MOVE[1])
    thermal = default_thermal_model()
    res = spline_optimum(robot, path, thermal, WRIST_RESOURCE, SplineOptions(knots=120))
    assert res.status.value == "optimal"
    prof, t_f = res.profile, res.profile.duration
    t = np.concatenate([np.linspace(0, 2e-3 * t_f, 2001), np.linspace((1 - 2e-3) * t_f, t_f, 2001)])
    s = prof.sample(t)
    dq = path.sample(np.clip(s.lam, 0.0, 1.0)).dq
    moving = np.abs(dq) > 1e-9
    assert np.all(np.sign(s.qd)[moving] == np.sign(dq)[moving])
    # the heat of the samples (fine Gauss rule) meets budget + resource as the solver's does
    xg, wg = np.polynomial.legendre.leggauss(8)
    edges = np.linspace(0.0, t_f, 20_001)
    half, mid = np.diff(edges) / 2, (edges[:-1] + edges[1:]) / 2
    nodes, w = (mid[:, None] + half[:, None] * xg).ravel(), (half[:, None] * wg).ravel()
    g = prof.sample(nodes)
    heat = thermal.A @ (w @ g.torque**2) + thermal.B @ (w @ g.qd**2)
    budget = thermal.budget_rate * t_f
    assert np.max((heat - budget - WRIST_RESOURCE) / budget) <= 1e-7


class _ConstantAccelerationLaw(TimeLaw):
    """λ̈ constant between stations (the peers' law in benchmarks/_peers.py): no ``h``, no
    interior λ̇ minima; the dense check must take it as it takes a spline law."""

    def __init__(self, knots: np.ndarray, rate_sq: np.ndarray) -> None:
        self.knots = knots
        sd = np.sqrt(rate_sq)
        self.times = np.concatenate([[0.0], np.cumsum(2 * np.diff(knots) / (sd[:-1] + sd[1:]))])
        self._sd, self._acc = sd, np.diff(rate_sq) / (2 * np.diff(knots))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def evaluate(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self._acc.size - 1)
        tau = t - self.times[i]
        lam = self.knots[i] + self._sd[i] * tau + 0.5 * self._acc[i] * tau * tau
        return lam, self._sd[i] + self._acc[i] * tau, self._acc[i]


def test_the_dense_check_takes_a_law_that_is_not_a_spline():
    # 16465aa read ``law.h`` for the exact interior minima and broke the peers' benchmark
    # (benchmarks/profiles.py --generated: AttributeError on toppra's station law).
    from thermopt_core.profiles.spline_optimum.verify import dense_violation

    robot, thermal = default_rx90(), default_thermal_model()
    path = LinearPath(np.zeros(6), np.array([0.6, -0.4, 0.5, 0.0, 0.3, 0.0]))
    s = np.linspace(0.0, 1.0, 41)
    law = _ConstantAccelerationLaw(s, 4.0 * np.sin(np.pi * s) ** 2)
    out = dense_violation(robot, path, thermal, np.full(thermal.n_points, 10.0), law, 1e-3)
    assert set(out) == {"monotone", "velocity", "torque", "thermal"}
    assert out["monotone"] <= 0.0  # λ̇ ≥ 0 everywhere: sd ≥ 0 at the stations, linear between
    assert law.least_interior_rate() == np.inf
