"""Issue 15: exact integrals across joint reversals, limits where they bind, an honest status,
t_f non-increasing in the knot count — on seeded generated motions, checked by an independent
verifier (tests/core/profiles/independent.py)."""

import numpy as np
import pytest

from thermopt_core.path import LinearPath, ViaPointPath
from thermopt_core.path.generate import PAYLOADS_KG, random_motion, random_motions, thermal_resource
from thermopt_core.profiles import SolveStatus, SplineOptions, SplineProblem, spline_optimum
from thermopt_core.profiles.spline import SplineTimeLaw
from thermopt_core.profiles.spline_optimum.knots import joint_reversals, knot_placement, path_breaks
from thermopt_core.profiles.spline_optimum.verify import exact_heat
from thermopt_core.thermal.defaults import default_thermal_model

from .independent import verify, worst


@pytest.fixture(scope="module")
def thermal():
    return default_thermal_model()


@pytest.fixture(scope="module")
def reversal_path():
    """Joints 1 and 3 go out and come back: each reverses once inside the path."""
    return ViaPointPath(
        np.array(
            [
                [-0.6, 0.2, -1.4, 0.1, 0.6, -0.5],
                [0.4, -0.1, -0.8, 0.3, 0.9, 0.2],
                [-0.2, 0.1, -1.2, 0.6, 1.1, 0.9],
            ]
        )
    )


def _solve(robot, path, thermal, resource=None, **opts):
    return spline_optimum(robot, path, thermal, resource, SplineOptions(**opts))


# ----- the generator -------------------------------------------------------------------------
def test_generator_is_seeded_and_stays_inside_the_joint_ranges(rx90):
    a, b = random_motions(rx90, 9, seed=11), random_motions(rx90, 9, seed=11)
    assert [m.label for m in a] == [m.label for m in b]
    assert all(np.array_equal(x.points, y.points) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0].points, random_motions(rx90, 9, seed=12)[0].points)
    for m in a:
        lo, hi = m.path.joint_extrema()
        assert np.all(lo >= rx90.lower) and np.all(hi <= rx90.upper)
        assert m.n_via == 0 or 2 <= m.n_via <= 4
    assert {m.payload_kg for m in a} == set(PAYLOADS_KG)
    assert {m.thermal for m in a} == {"active", "inactive"}
    assert sum(m.n_via > 0 for m in a) == round(0.4 * 9)


def test_generated_resources_make_the_thermal_constraint_bind_or_not(rx90, thermal):
    rng = np.random.default_rng(3)
    for kind in ("active", "inactive"):
        m = random_motion(rx90, rng, 0, 3.0, kind)
        robot = m.robot(rx90)
        res = _solve(robot, m.path, thermal, thermal_resource(robot, m, thermal))
        slack = verify(robot, m.path, thermal, res.profile.time_law, thermal_resource(robot, m, thermal))
        if kind == "active":
            assert slack["thermal"] > -1e-6  # the budget binds
        else:
            assert slack["thermal"] < -0.1


# ----- knots ---------------------------------------------------------------------------------
def test_knots_hold_every_reversal_and_breakpoint_and_are_nested(rx90, reversal_path):
    rev = joint_reversals(reversal_path)
    assert rev.size >= 2
    dq = reversal_path.sample(np.concatenate([rev - 1e-6, rev + 1e-6])).dq
    flips = np.sign(dq[: rev.size]) != np.sign(dq[rev.size :])
    assert np.all(flips.any(axis=1))  # each is a sign change of some joint
    previous = None
    for n in (5, 8, 15, 16, 30):
        knots, h0 = knot_placement(rx90, reversal_path, n)
        assert knots.size == n + rev.size + path_breaks(reversal_path).size
        assert np.all(
            np.min(np.abs(knots[:, None] - np.concatenate([rev, path_breaks(reversal_path)])), axis=0) < 1e-15
        )
        assert np.all(h0 > 0)
        if previous is not None:
            assert np.all(np.isin(previous, knots))
        previous = knots


# ----- exact heat across reversals -------------------------------------------------------------
def test_heat_through_joint_reversals_equals_a_fine_reference(rx90, reversal_path, thermal):
    res = _solve(rx90, reversal_path, thermal)
    law = res.profile.time_law
    ref = verify(rx90, reversal_path, thermal, law)["heat"]
    # the optimiser's own quadrature, and the library's dense check
    assert np.max(np.abs(res.heat - ref) / ref) <= 1e-9
    assert np.max(np.abs(exact_heat(rx90, reversal_path, thermal, law) - ref) / ref) <= 1e-12
    # the same Gauss rule on knots placed without the reversals is visibly off: the test can fail
    lam = np.linspace(0.0, 1.0, 12)
    t = np.concatenate([[0.0], np.cumsum(np.full(11, law.duration / 11))])
    naive = SplineProblem(rx90, reversal_path, thermal, lam, None, SplineOptions(knots=12))
    h = np.diff(t)
    shifted = SplineTimeLaw(lam, h)
    ref_naive = verify(rx90, reversal_path, thermal, shifted)["heat"]
    assert np.max(np.abs(naive._state(h).heat - ref_naive) / ref_naive) > 1e-6


def test_reversal_knots_check_the_torque_on_both_sides(rx90, reversal_path):
    knots = knot_placement(rx90, reversal_path, 10)[0]
    problem = SplineProblem(rx90, reversal_path, None, knots, None)
    n, n_j = knots.size, rx90.n_joints
    margin = problem._rev_margin.reshape(-1, n_j)[:n] * problem.tlim  # N·m, (knots, joints)
    # which joint flips at which knot, from the path itself on both sides of each knot
    eps = 1e-7
    left = np.sign(reversal_path.sample(np.clip(knots - eps, 0, 1)).dq)
    right = np.sign(reversal_path.sample(np.clip(knots + eps, 0, 1)).dq)
    flips = (left != right)[1:-1]
    assert flips.sum() >= 2
    np.testing.assert_allclose(margin[1:-1], np.where(flips, rx90.coulomb, 0.0), rtol=1e-12, atol=1e-12)
    # the torque rows at a reversal knot hold with the Coulomb torque on either side
    h = knot_placement(rx90, reversal_path, 10)[1] * 3
    s = problem._state(h)
    k, j = np.argwhere(flips)[0]
    k += 1
    tq = s.torque[j, k]
    up = problem._blocks["torque_upper"].start + k * n_j + j
    lo = problem._blocks["torque_lower"].start + k * n_j + j
    assert s.con[up] == pytest.approx(1 - (tq + rx90.coulomb[j]) / problem.tlim[j], abs=1e-12)
    assert s.con[lo] == pytest.approx(1 + (tq - rx90.coulomb[j]) / problem.tlim[j], abs=1e-12)


# ----- limits where they bind, honest status --------------------------------------------------
def test_status_is_repaired_whenever_a_stretch_was_applied(rx90, reversal_path, thermal):
    # one check point per piece and none added: the torque peaks between them, the dense check
    # stretches time, and the status says so
    sparse = _solve(rx90, reversal_path, None, knots=8, limit_points_per_piece=1, adaptive_points=0)
    assert sparse.stretch > 1.0
    assert sparse.status is SolveStatus.REPAIRED
    assert sparse.repaired
    assert sparse.info["dense_check"]["torque"] > 0 or sparse.info["dense_check"]["velocity"] > 0
    # the adaptive check points find the peaks: no repair, optimal
    good = _solve(rx90, reversal_path, None, knots=8)
    assert good.status is SolveStatus.OPTIMAL and good.stretch == 1.0
    assert good.duration <= sparse.duration


def _generated(rx90, thermal, count, seed):
    out = []
    for m in random_motions(rx90, count, seed=seed):
        robot = m.robot(rx90)
        out.append((m, robot, m.path, thermal_resource(robot, m, thermal)))
    return out


@pytest.mark.parametrize("seed", [101])
def test_generated_motions_pass_the_independent_verifier(rx90, thermal, seed):
    for m, robot, path, p in _generated(rx90, thermal, 5, seed):
        res = spline_optimum(robot, path, thermal, p)
        v = verify(robot, path, thermal, res.profile.time_law, p)
        assert worst(v) <= 1e-6, (m.label, v)
        assert (res.stretch != 1.0) == (res.status is SolveStatus.REPAIRED) or res.status not in (
            SolveStatus.OPTIMAL,
            SolveStatus.REPAIRED,
        )
        assert res.info["slsqp_fallbacks"] == 0, m.label


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7, 8])
def test_generated_motions_pass_the_independent_verifier_slow(rx90, thermal, seed):
    test_generated_motions_pass_the_independent_verifier(rx90, thermal, seed)


def _knot_sweep(robot, path, thermal, p, counts):
    return [spline_optimum(robot, path, thermal, p, SplineOptions(knots=k)).duration for k in counts]


def test_duration_does_not_increase_with_the_knot_count(rx90, thermal, reversal_path):
    cases = [(rx90, reversal_path, thermal, None)]
    cases += [(robot, path, thermal, p) for _, robot, path, p in _generated(rx90, thermal, 3, 202)]
    for robot, path, th, p in cases:
        tf = _knot_sweep(robot, path, th, p, (8, 15, 30))
        assert all(b <= a * (1 + 1e-9) for a, b in zip(tf, tf[1:], strict=False)), tf


@pytest.mark.slow
def test_duration_does_not_increase_with_the_knot_count_slow(rx90, thermal):
    for _, robot, path, p in _generated(rx90, thermal, 8, 303):
        tf = _knot_sweep(robot, path, thermal, p, (8, 15, 30, 60, 120))
        assert all(b <= a * (1 + 1e-9) for a, b in zip(tf, tf[1:], strict=False)), tf


def test_straight_path_has_no_reversal_knots(rx90):
    path = LinearPath(
        np.array([-1.0, 0.3, -1.6, 0.2, 0.5, -1.0]), np.array([1.2, -0.2, -0.9, -0.5, 1.0, 1.5])
    )
    assert joint_reversals(path).size == 0
    assert knot_placement(rx90, path, 30)[0].size == 30


def test_a_profile_no_stretch_repairs_is_refused_not_stretched_without_end(rx90):
    """A review's two-level bounds search (heavy_hold at T_max 49 °C): an 8 kg part whose heat grows
    as the motion slows, a resource below it. The optimum used to run back by 1e-5 at its start
    (λ̈(0) < 0), 2.4e-10 over its budget on the dense check, and the stretch's doubling steps took
    the motion to 10⁴ s of 1 ms samples (24 GB). With the end row that keeps λ̈(0) ≥ 0 (review 18p)
    it is solved, exact by the independent verifier; a law over this budget at every stretch is
    still refused past ×1.5, not stretched without end."""
    from tests.core.profiles.independent import verify, worst
    from thermopt_core.profiles import InfeasibleBudgetError
    from thermopt_core.profiles.spline_optimum.verify import _verify_and_stretch
    from thermopt_core.robot import Payload

    robot = rx90.with_payload(Payload.point_mass(8.0, 0.1))
    thermal = default_thermal_model().with_limits(t_max_c=49.0)
    path = LinearPath(
        np.array([0.0, -1.3, -1.1, 0.0, -0.7, 0.0]), np.array([0.6, -0.2, -1.3, 0.0, -1.6, 0.0])
    )
    p = np.array([-3.7442746008149186, 14.609012196856117, -14.693877386884662])
    p = np.concatenate([p, [-3.878868138686291, 8.094776371209, -0.44598661801987566]])
    opt = SplineOptions(limit_bound_knots=0, limit_margin=0.036914)
    res = spline_optimum(robot, path, thermal, p, opt)
    law = res.profile.time_law
    assert res.status.value == "optimal" and res.stretch == 1.0
    assert worst(verify(robot, path, thermal, law, p)) <= 1e-9
    with pytest.raises(InfeasibleBudgetError, match="no stretch up to"):
        _verify_and_stretch(robot, path, thermal, p - 0.5, law.knots, np.asarray(law.h), opt)


def _cooling_straight(payload_kg: float, dq: np.ndarray):
    from thermopt_core.robot import Payload, default_rx90

    robot = default_rx90(Payload.point_mass(payload_kg))
    q0 = np.array([0.3, -0.5, 0.8, 0.2, 0.4, 0.1])
    q1 = q0 + dq
    q1[4] = min(q1[4], robot.upper[4] - 1e-6)
    return robot, LinearPath(q0, q1)


def test_a_cooling_motion_that_crawls_never_runs_back(thermal):
    """Review 18p: an 11 kg part, J5 to its limit, a resource 10× the budget of the limit-bound
    motion below zero (the optimum crawls to use up time). λ̇ dipped to −5.5e-8 s⁻¹ between the
    check points, inside the old 1e-6 tolerance, so the status said `optimal` while an evaluator
    taking F_s·sign(q̇) from the law found the heat 5.4e-3 of the budget over. Now every dip below 0
    gets a row at its exact minimum (an end piece's at its end), and the law moves forward
    everywhere: λ̇ ≥ 0 at every piece's exact minimum, λ̈(0) ≥ 0, λ̈(t_f) ≤ 0."""
    robot, path = _cooling_straight(11.0, np.array([0.6, 0.0, 0.0, 0.0, 2.0, 0.0]))
    t_lb = spline_optimum(robot, path, None, None, SplineOptions(limit_bound_knots=0)).duration
    p = -10 * thermal.budget_rate * t_lb
    res = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0))
    law = res.profile.time_law
    assert res.status is SolveStatus.OPTIMAL and res.duration > 5 * t_lb
    assert law.least_interior_rate() >= 0 and law.acc[0] >= 0 and law.acc[-1] <= 0
    assert res.info["dense_check"]["monotone"] <= 1e-12
    assert worst(verify(robot, path, thermal, law, p)) <= 1e-9


def test_a_zig_zag_cooling_motion_crawls_through_interior_pieces_exactly(thermal):
    """Review 18p: J2, J3 and J5 reverse at both via points of a 6 kg zig-zag whose resource is
    10× the limit-bound budget below zero; the optimum crawls through interior pieces, and a row
    at each dip's exact minimum let the dip re-form beside it in each of the 8 check-point rounds:
    `solver_stopped`, λ̇·t_f down to −7e-7, the independent heat +5e-5 over. A row on each interior
    piece's middle Bernstein coefficient of λ̇ holds λ̇ ≥ 0 on the whole piece."""
    from thermopt_core.path.geometry import ViaPointPath
    from thermopt_core.robot import Payload, default_rx90

    robot = default_rx90(Payload.point_mass(6.0))
    q0 = np.array([0.3, -0.5, 0.8, 0.2, 0.4, 0.1])
    pts = [q0.copy()]
    for k in (1, 2, 3):
        q, sign = q0.copy(), 1 if k % 2 else -1
        q[0] += 0.15 * k
        q[[1, 2, 4]] += sign * np.array([0.5, 0.6, 0.7])
        pts.append(q)
    path = ViaPointPath(np.array(pts))
    t_lb = spline_optimum(robot, path, None, None, SplineOptions(limit_bound_knots=0)).duration
    p = -10 * thermal.budget_rate * t_lb
    res = spline_optimum(robot, path, thermal, p)
    law = res.profile.time_law
    assert res.status is SolveStatus.OPTIMAL and res.duration > 5 * t_lb
    assert res.info["dense_check"]["monotone"] <= 1e-12
    assert law.least_interior_rate() >= 0
    assert worst(verify(robot, path, thermal, law, p)) <= 1e-9


def test_a_law_that_runs_back_is_never_called_feasible(thermal, monkeypatch):
    """Review 18p: a law stopped at the iteration limit whose λ̇ dips below 0 between check points
    (here: no check-point moves, a 0 kg motion with a resource of −3000 K·s) kept the status
    `iteration_limit` ("the profile is feasible, maybe not optimal") at 8 iterations, and at 7
    became `repaired` (stretched); the downgrade applied to `optimal` only. The interior pieces'
    hull rows (session 17) keep this law from running back, so they are left out here: the
    status rule must hold for any law that does."""
    from thermopt_core.profiles.spline_optimum.problem import SplineProblem

    bind = SplineProblem._bind

    def without_hull_rows(self, thermal_, resource):
        self._hull_pieces = np.arange(0)
        bind(self, thermal_, resource)

    monkeypatch.setattr(SplineProblem, "_bind", without_hull_rows)
    robot, path = _cooling_straight(0.0, np.array([0.5, 0.4, -0.3, 0.2, 0.3, 0.1]))
    for extra in ({"max_iter": 7}, {"max_iter": 8}, {}):
        opt = SplineOptions(limit_bound_knots=0, adapt_rounds=0, **extra)
        res = spline_optimum(robot, path, thermal, np.full(6, -3000.0), opt)
        assert res.info["dense_check"]["monotone"] > 1e-12, extra
        assert res.status is SolveStatus.SOLVER_STOPPED, extra
        assert res.info["solver_message"].startswith("not a feasible profile: the time law runs back")


def test_the_dense_check_in_blocks_is_the_same_check(monkeypatch, rx90, thermal):
    """Review 18p: a motion of hours (a resource far below zero) took gigabytes in one RNEA pass
    over its millions of 1 ms samples; the re-check now runs in blocks, with the same figures."""
    import importlib

    verify_mod = importlib.import_module("thermopt_core.profiles.spline_optimum.verify")
    _, robot, path, p = _generated(rx90, thermal, 1, 404)[0]
    law = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0)).profile.time_law
    whole = verify_mod.dense_violation(robot, path, thermal, p, law, 1e-3)
    heat = verify_mod.exact_heat(robot, path, thermal, law)
    monkeypatch.setattr(verify_mod, "_CHUNK", 97)
    blocks = verify_mod.dense_violation(robot, path, thermal, p, law, 1e-3)
    assert blocks.keys() == whole.keys()
    for key in ("monotone", "velocity", "torque"):
        assert blocks[key] == whole[key], key
    assert blocks["thermal"] == pytest.approx(whole["thermal"], abs=1e-13)
    np.testing.assert_allclose(verify_mod.exact_heat(robot, path, thermal, law), heat, rtol=1e-13)


def test_the_dense_check_by_the_interpolant_is_the_rnea_check(monkeypatch, rx90, thermal):
    """The solve's dense re-check takes the grid's and heat nodes' torques from the problem's
    piece interpolant of m, c, g (RNEA at the near-limit peaks): the same figures as RNEA
    everywhere, to rounding, on straight and via motions, limit- and thermally bound; an
    interpolant that disagrees with RNEA at the knot spans' middles is not used."""
    import importlib

    from thermopt_core.profiles.spline_optimum.solve import _setup

    verify_mod = importlib.import_module("thermopt_core.profiles.spline_optimum.verify")
    opt = SplineOptions(limit_bound_knots=0)
    for label, robot, path, p in _generated(rx90, thermal, 6, 2718):
        problem, _ = _setup(robot, path, thermal, p, opt)
        law = spline_optimum(robot, path, thermal, p, opt).profile.time_law
        assert verify_mod._interpolant_agrees(robot, path, law, problem.coefficients), label
        by_rnea = verify_mod.dense_violation(robot, path, thermal, p, law, 1e-3)
        fast = verify_mod.dense_violation(
            robot, path, thermal, p, law, 1e-3, coefficients=problem.coefficients
        )
        assert fast.keys() == by_rnea.keys()
        for key, value in by_rnea.items():
            assert fast[key] == pytest.approx(value, abs=1e-12), (label, key)
    # an interpolant off by 1e-6 of the peak torque is caught and RNEA is used throughout
    coef = problem.coefficients
    wrong = type("Wrong", (), {"values_at": lambda self, lam: coef.values_at(lam) * (1 + 1e-6)})()
    off = verify_mod.dense_violation(robot, path, thermal, p, law, 1e-3, coefficients=wrong)
    assert off == by_rnea


def test_spline_inputs_of_the_wrong_kind_are_named(rx90, thermal, reversal_path):
    """Review 18p: a bare array as the path or a dict as the thermal model raised AttributeError
    from deep inside; NaN or negative friction was taken (NaN failed as 'no duration satisfies the
    limits', negative friction was solved to `optimal`)."""
    from thermopt_core.errors import InvalidInput

    with pytest.raises(InvalidInput, match="path: a JointPath"):
        spline_optimum(rx90, np.zeros((2, 6)), thermal)
    with pytest.raises(InvalidInput, match="thermal: a ThermalModel"):
        spline_optimum(rx90, reversal_path, {"A": 1})
    with pytest.raises(InvalidInput, match="robot: a RobotModel"):
        spline_optimum("rx90", reversal_path, thermal)
    for bad in (np.full(6, np.nan), -np.ones(6)):
        with pytest.raises(InvalidInput, match="coulomb: finite values ≥ 0"):
            rx90.with_friction(rx90.viscous, bad)
    with pytest.raises(InvalidInput, match="viscous: 6 values"):
        rx90.with_friction(np.ones(5), rx90.coulomb)


def test_a_count_whose_own_solve_fails_is_not_longer_than_a_coarser_one(thermal):
    """Review 18p (F5): a 1e-3 rad J1 motion at 60 knots needed the SLSQP fallback and ended
    `repaired` (stretch 1 + 1.7e-9) at 0.0055058 s, longer than the 0.0055051 s of 30 knots, which
    the default refinement took to 120 knots. A count whose own solve is not optimal now takes
    the coarser chain when that is optimal and no longer."""
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    q0 = np.array([0.3, -0.5, 0.8, 0.2, 0.4, 0.1])
    path = LinearPath(q0, q0 + 1e-3 * np.eye(6)[0])
    p = 2.0 * (thermal.A @ robot.peak_torque**2 + thermal.B @ robot.velocity_limit**2)
    # (here the 60-knot solve alone ends `repaired`, with a fallback: the case)
    durations = []
    for n in (15, 30, 60, 120):
        res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=n))
        assert res.status is SolveStatus.OPTIMAL, n
        durations.append(res.duration)
    assert all(b <= a * (1 + 1e-10) for a, b in zip(durations, durations[1:], strict=False)), durations


def test_a_dwell_at_the_floor_of_the_monotone_rows_keeps_the_solve(thermal):
    """A cooling motion that dwells at its end pose (generated seed 555, motion 7, 6× its
    limit-bound budget below zero) ended its SQP with λ̇·t_f = 1.6e-9 against the rows' floor of
    1e-8: no stretch lifts λ̇·t_f, so the solve fell back to its start, 8.5 % longer
    (`solver_stopped`, 7.1324 s where 15, 20 and 40 knots end at 6.574–6.577 s). A λ̇ row met down
    to λ̇·t_f ≥ 0 is met: the law does not run back there."""
    from thermopt_core.path.generate import random_motions
    from thermopt_core.robot import default_rx90

    base = default_rx90()
    motion = list(random_motions(base, 10, seed=555, via_fraction=0.5, max_via=4))[7]
    robot, path = motion.robot(base), motion.path
    t_lb = spline_optimum(robot, path, None, None, SplineOptions(limit_bound_knots=0)).duration
    p = -6.0 * thermal.budget_rate * t_lb
    res = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0))
    assert res.status in (SolveStatus.OPTIMAL, SolveStatus.REPAIRED), res.info["solver_message"]
    assert res.duration < 6.58 and res.duration < 0.95 * res.initial_duration
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9


def test_a_torque_peak_between_the_dense_samples_is_found_and_repaired(thermal):
    """Review 19p: J1 and J2 reverse at each of three via points, 5 kg, 8 knots with zero end
    accelerations; the dense re-check sampled every 1 ms and missed a J1 torque peak about 1 ms
    wide between two samples, so the `repaired` profile (stretch 1 + 9e-5) stayed +1.1e-4 over
    its peak torque. Each near-limit maximum of the samples is now refined by parabolic steps."""
    from thermopt_core.path.generate import GeneratedMotion, thermal_resource
    from thermopt_core.path.geometry import ViaPointPath
    from thermopt_core.robot import Payload, default_rx90

    robot = default_rx90(Payload.point_mass(5.0))
    a, e = np.array([0.0, -0.8, -1.4, 0.0, -0.9, 0.0]), np.eye(6)
    pts = np.array([a + 0.1 * (k % 2) * (e[0] + e[1]) for k in range(5)])
    path = ViaPointPath(pts)
    p = thermal_resource(robot, GeneratedMotion("x", pts, 0.0, "inactive"), thermal)
    res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=8, zero_end_acceleration=True))
    assert res.status in (SolveStatus.OPTIMAL, SolveStatus.REPAIRED)
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9


def test_the_refinement_target_count_takes_the_coarser_chain_too(thermal):
    """Review 19p: a 2 mrad J1 move with zero end accelerations was `optimal` at 15 / 30 / 60 knots
    and `repaired` (after an SLSQP hand-over), 2.8 ns longer, at 120 — the refinement's own count,
    which the coarser chain skipped."""
    from thermopt_core.path.generate import GeneratedMotion, thermal_resource
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    a = np.array([0.0, -0.8, -1.4, 0.0, -0.9, 0.0])
    pts = np.array([a, a + 2e-3 * np.eye(6)[0]])
    path = LinearPath(pts[0], pts[1])
    p = thermal_resource(robot, GeneratedMotion("x", pts, 0.0, "active"), thermal)
    durations = []
    for n in (15, 30, 60, 120):
        res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=n, zero_end_acceleration=True))
        assert res.status is SolveStatus.OPTIMAL, (n, res.info["solver_message"])
        durations.append(res.duration)
    assert all(b <= a * (1 + 1e-10) for a, b in zip(durations, durations[1:], strict=False)), durations


@pytest.mark.parametrize("size", [2e-3, 1e-6])
def test_a_short_motion_is_optimal_only_inside_its_heat_budget_relative_to_it(thermal, size):
    """Review 19p, F4: the thermal rows are seconds of budget and were met to the SQP's 1e-9, so
    1e-9 / t_f relative to budget·t_f: a 0.7 ms J1 nudge ended `optimal` 2.0e-7 over its budget
    (120 knots), 1.4e-9 at 15. The own SQP's tolerance is now 1e-9·min(1 s, t_start / 2)."""
    from thermopt_core.path.generate import GeneratedMotion
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    a = np.array([0.0, -0.8, -1.4, 0.0, -0.9, 0.0])
    pts = np.array([a, a + size * np.eye(6)[0]])
    path = LinearPath(pts[0], pts[1])
    p = thermal_resource(robot, GeneratedMotion("x", pts, 0.0, "active"), thermal)
    for n in (15, 30, 120):
        res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=n))
        assert res.status is SolveStatus.OPTIMAL, (n, res.info["solver_message"])
        v = verify(robot, path, thermal, res.profile.time_law, p, dt=res.duration / 200)
        assert v["thermal"] <= 1e-9, (n, v)
        assert worst(v) <= 1e-9, (n, v)


def _zig_zag(direction, amp: float, n_via: int) -> ViaPointPath:
    """Review 20p's zig-zags: a → a + d → a … through n_via via points, growing 10 % per leg."""
    a = np.array([-0.3, -0.9, -1.1, 0.4, -0.6, -0.2])
    d = np.asarray(direction, dtype=float)
    return ViaPointPath(np.array([a + (amp * d if k % 2 else 0) * (1 + 0.1 * k) for k in range(n_via + 2)]))


def test_a_repaired_law_is_inside_at_a_peak_beside_a_knot(thermal):
    """Review 20p, F1: a knot 0.7 ms from a J4 torque peak put a kink among the three samples the
    parabolic refinement fitted, its vertex 0.27 ms off, and the `repaired` law stayed +3.0e-5 over
    the peak torque (own check −2.0e-7). The peaks are now searched for on nested grids."""
    from thermopt_core.robot import default_rx90
    from thermopt_core.robot.parameters import Payload

    robot = default_rx90(Payload.point_mass(11.0))
    path = _zig_zag(np.eye(6)[3] - np.eye(6)[5], 0.15, 5)
    p = thermal_resource(robot, _motion_of(path), thermal)
    # (at 8 knots fixed: at the defaults that optimum is now refined to 120 knots, not repaired)
    opt = SplineOptions(knots=8, zero_end_acceleration=True, limit_bound_knots=0)
    res = spline_optimum(robot, path, thermal, p, opt)
    assert res.status is SolveStatus.REPAIRED and res.stretch > 1.0
    v = verify(robot, path, thermal, res.profile.time_law, p)
    assert v["torque"] <= 1e-6 and worst(v) <= 1e-6, v
    # the law on a 2 µs grid around the peak the review found (J4, t ≈ 0.0578 s)
    law = res.profile.time_law
    t = np.linspace(0.05, 0.065, 7501) * law.duration / 0.5070625
    lam, ld, ldd = law.evaluate(t)
    s = path.sample(np.clip(lam, 0, 1))
    qd = s.dq * ld[:, None]
    tau = robot.rnea(s.q, qd, s.ddq * (ld * ld)[:, None] + s.dq * ldd[:, None])
    tau += robot.viscous * qd + robot.coulomb * np.sign(s.dq)
    assert np.max(np.abs(tau) / robot.peak_torque - 1) <= 1e-9


def _motion_of(path):
    from thermopt_core.path.generate import GeneratedMotion

    return GeneratedMotion("x", np.asarray(path._points), 0.0, "inactive")


def test_fifteen_knots_fall_back_to_the_chain_from_eight(thermal):
    """Review 20p, F2: the chain from half the knots was the fallback of a count whose own solve is
    not optimal, but 15 // 2 = 7 is below the least count, so 15 knots had none: 16 of 96 zig-zags
    ended `repaired` at 15 knots, 3–14 % longer than at 8 and 30 (0.60962 s against 0.53916 s
    here). The coarser count is now max(8, knots // 2)."""
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    path = _zig_zag([1, 0.6, -0.5, 1, 0.8, 1.2], 0.07, 5)
    p = thermal_resource(robot, _motion_of(path), thermal)
    durations = {}
    for n in (8, 15, 30):
        res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=n, zero_end_acceleration=True))
        assert res.status is SolveStatus.OPTIMAL, (n, res.status, res.info["knot_chain"])
        assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9
        durations[n] = res.duration
    assert durations[15] <= durations[8] * (1 + 1e-9)
    assert durations[30] <= durations[15] * (1 + 1e-9)


def test_a_repaired_result_at_the_least_count_is_refined_too(thermal):
    """Review 20q, M1: at 8 knots (no coarser count) the solver's optimum, stretched 1 + 7.8e-5 by the
    dense check, stayed `repaired` at 0.542463 s, 39 % longer than the 0.389402 s `optimal` at 15 and 30
    knots: only `optimal` results were refined to 120 knots. A repaired law is a feasible start too."""
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    e, a = np.eye(6), np.array([0.4, -0.5, -1.5, -0.3, -0.9, 0.5])
    path = ViaPointPath(
        np.array([a + (0.1 * (e[2] - 0.8 * e[4]) if k % 2 else 0) * (1 + 0.13 * k) for k in range(6)])
    )
    p = thermal_resource(robot, _motion_of(path), thermal)
    fixed = spline_optimum(
        robot, path, thermal, p, SplineOptions(knots=8, zero_end_acceleration=True, limit_bound_knots=0)
    )
    assert fixed.status is SolveStatus.REPAIRED  # the premise: the 8-knot solve itself is repaired
    res = spline_optimum(robot, path, thermal, p, SplineOptions(knots=8, zero_end_acceleration=True))
    assert res.status is SolveStatus.OPTIMAL and res.info["knot_chain"] == [8, 120]
    assert res.duration < fixed.duration * 0.8
    fifteen = spline_optimum(robot, path, thermal, p, SplineOptions(knots=15, zero_end_acceleration=True))
    assert res.duration <= fifteen.duration * (1 + 1e-9)
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9
