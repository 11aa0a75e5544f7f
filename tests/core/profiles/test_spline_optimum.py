import numpy as np
import pinocchio as pin
import pytest

from thermopt_core.profiles import (
    InfeasibleBudgetError,
    MotionDescriptor,
    SolveStatus,
    SplineOptions,
    SplineProblem,
    bang_zero_bang,
    spline_optimum,
)
from thermopt_core.profiles.spline import SplineTimeLaw, knot_accelerations
from thermopt_core.profiles.spline_optimum.start import _initial_shape
from thermopt_core.robot import Payload
from thermopt_core.thermal import ThermalModel

from .conftest import FLAT, single_axis_model


def independent_check(robot, path, thermal, law, resource=None, dt=1e-3):
    """Re-evaluate a time law on a dt grid with per-sample pinocchio.rnea (not the optimiser's code)."""
    t = np.linspace(0.0, law.duration, int(np.ceil(law.duration / dt)) + 1)
    lam, ld, ldd = law.evaluate(t)
    s = path.sample(lam)
    qd = s.dq * ld[:, None]
    qdd = s.ddq * ld[:, None] ** 2 + s.dq * ldd[:, None]
    data = robot.model.createData()
    tau = np.array([pin.rnea(robot.model, data, s.q[i], qd[i], qdd[i]) for i in range(t.size)])
    # the side of the motion at the rest ends (λ̇ = 0 up to rounding there; λ̇ ≥ 0 is checked)
    tau += robot.viscous * qd + robot.coulomb * np.sign(s.dq)
    out = {
        "velocity": np.max(np.abs(qd) / robot.velocity_limit),
        "torque": np.max(np.abs(tau) / robot.peak_torque),
        "monotone": ld.min(),
        "end": s.q[-1],
    }
    if thermal is not None:
        heat = np.trapezoid(tau**2, t, axis=0) @ thermal.A.T + np.trapezoid(qd**2, t, axis=0) @ thermal.B.T
        p = np.zeros(thermal.n_points) if resource is None else resource
        out["thermal"] = (heat - thermal.budget_rate * law.duration - p) / (
            thermal.budget_rate * law.duration
        )
    return out


def _fd(problem, h, step=1e-6):
    jac = np.empty((problem.evaluate(h, False)[1].size, h.size))
    for k in range(h.size):
        e = np.zeros_like(h)
        e[k] = step * h[k]
        jac[:, k] = (problem.evaluate(h + e, False)[1] - problem.evaluate(h - e, False)[1]) / (2 * e[k])
    return jac


@pytest.mark.parametrize("quadrature", ["gauss", "trapezoid"])
@pytest.mark.parametrize("which", ["axis1", "six_dof", "via"])
def test_analytic_gradients_match_central_differences(
    rx90, axis1_path, six_dof_path, casing_model, quadrature, which
):
    from thermopt_core.path import ViaPointPath

    path = {
        "axis1": axis1_path,
        "six_dof": six_dof_path,
        "via": ViaPointPath(
            np.vstack([six_dof_path.start, [0.2, 0.0, -1.1, -0.1, 0.9, 0.4], six_dof_path.end])
        ),
    }[which]
    knots, h0 = _initial_shape(rx90, path, 12)
    rng = np.random.default_rng(7)
    h = h0 * rng.uniform(0.8, 1.6, h0.size)
    opts = SplineOptions(knots=12, quadrature=quadrature, zero_end_acceleration=True)
    problem = SplineProblem(rx90.with_payload(Payload.point_mass(3.0)), path, casing_model, knots, None, opts)
    _, c, eq, jac, jac_eq = problem.evaluate(h)
    fd = _fd(problem, h)
    scale = np.maximum(np.abs(fd), 1e-3 * np.abs(fd).max())
    assert np.max(np.abs(jac - fd) / scale) < 1e-6
    fd_eq = np.empty_like(jac_eq)
    for k in range(h.size):
        e = np.zeros_like(h)
        e[k] = 1e-6 * h[k]
        fd_eq[:, k] = (problem.evaluate(h + e, False)[2] - problem.evaluate(h - e, False)[2]) / (2 * e[k])
    np.testing.assert_allclose(jac_eq, fd_eq, rtol=1e-6, atol=1e-6 * np.abs(fd_eq).max())


def test_knot_accelerations_solve_the_tridiagonal_system():
    rng = np.random.default_rng(3)
    knots = np.sort(np.concatenate([[0, 1], rng.uniform(0, 1, 8)]))
    h = rng.uniform(0.05, 0.3, 9)
    acc = knot_accelerations(knots, h)
    n = knots.size
    C = np.zeros((n, n))
    for i in range(n - 1):
        C[i, i] += 2 * h[i]
        C[i + 1, i + 1] += 2 * h[i]
        C[i, i + 1] = C[i + 1, i] = h[i]
    s = np.diff(knots) / h
    d = 6 * np.concatenate([[s[0]], np.diff(s), [-s[-1]]])
    np.testing.assert_allclose(acc, np.linalg.solve(C, d), rtol=1e-12)
    law = SplineTimeLaw(knots, h)
    lam, ld, _ = law.evaluate(law.times)
    np.testing.assert_allclose(lam, knots, atol=1e-14)
    assert abs(ld[0]) < 1e-14 and abs(ld[-1]) < 1e-12


@pytest.mark.parametrize("zero_end", [False, True])
def test_six_dof_optimum_satisfies_every_constraint_densely(rx90, six_dof_path, casing_model, zero_end):
    robot = rx90.with_payload(Payload.point_mass(6.0))
    res = spline_optimum(
        robot, six_dof_path, casing_model, options=SplineOptions(zero_end_acceleration=zero_end)
    )
    assert res.status is SolveStatus.OPTIMAL, res.info
    assert res.duration < res.initial_duration
    chk = independent_check(robot, six_dof_path, casing_model, res.profile.time_law)
    assert chk["velocity"] <= 1 + 1e-9 and chk["torque"] <= 1 + 1e-9
    # a 1 ms trapezoid sum is itself ~1e-5 off: that is the resolution of this check
    assert np.all(chk["thermal"] <= 1e-4) and chk["monotone"] >= -1e-12
    np.testing.assert_allclose(chk["end"], six_dof_path.end, atol=1e-12)
    # something binds: the optimum is not slack everywhere
    assert max(chk["velocity"], chk["torque"], 1 + chk["thermal"].max()) > 0.999
    if zero_end:
        acc = res.profile.time_law.acc
        assert abs(acc[0]) < 1e-6 and abs(acc[-1]) < 1e-6


def test_first_iterate_is_feasible_and_slower(rx90, six_dof_path, casing_model):
    res = spline_optimum(rx90, six_dof_path, casing_model, options=SplineOptions(limit_bound_knots=0))
    knots = res.profile.time_law.knots
    problem = SplineProblem(rx90, six_dof_path, casing_model, knots)
    assert res.initial_duration > res.duration
    from thermopt_core.profiles.spline_optimum.start import _first_iterate, _stretch_until_feasible

    h0 = _initial_shape(rx90, six_dof_path, 30)[1]
    h_start, _, state = _first_iterate(problem, h0)
    assert np.array_equal(state.h, h_start)  # the state it returns is the one at h_start
    assert h_start.sum() == pytest.approx(res.initial_duration, rel=1e-12)  # the start the solver had
    assert problem.feasible(h_start)
    assert not problem.feasible(h_start / 1.01)  # the dichotomy stops at the boundary
    # limit-bound here: the equalised shape starts well below the uniformly stretched nominal one
    h_uniform, _ = _stretch_until_feasible(problem, h0)
    assert problem.feasible(h_uniform) and not problem.feasible(h_uniform / 1.01)
    assert h_start.sum() < 0.9 * h_uniform.sum()


@pytest.mark.parametrize("knots", [10, 30, 100])
def test_converges_for_10_to_100_knots(rx90, axis1_path, knots):
    th = single_axis_model()
    res = spline_optimum(
        rx90, axis1_path, th, options=SplineOptions(knots=knots, velocity_limits=False, torque_limits=False)
    )
    assert res.status is SolveStatus.OPTIMAL
    chk = independent_check(rx90, axis1_path, th, res.profile.time_law)
    assert abs(chk["thermal"][0]) < 1e-4  # the thermal constraint is active at the optimum


def test_more_knots_converge_to_a_limit(rx90, axis1_path):
    th = single_axis_model()
    opts = {"velocity_limits": False, "torque_limits": False, "limit_bound_knots": 0}  # at k knots
    t = [
        spline_optimum(rx90, axis1_path, th, options=SplineOptions(knots=k, **opts)).duration
        for k in (10, 30, 100)
    ]
    assert abs(t[2] - t[1]) < abs(t[1] - t[0])


def test_trapezoid_rule_is_the_reports_approximation(rx90, axis1_path):
    th = single_axis_model()
    opts = {"velocity_limits": False, "torque_limits": False, "knots": 12}
    gauss = spline_optimum(rx90, axis1_path, th, options=SplineOptions(**opts))
    trap = spline_optimum(
        rx90, axis1_path, th, options=SplineOptions(quadrature="trapezoid", **opts, verify_dt=0)
    )
    assert trap.duration != pytest.approx(gauss.duration, rel=1e-6)
    assert trap.duration == pytest.approx(gauss.duration, rel=0.05)


def test_nlopt_and_scipy_slsqp_agree(rx90, six_dof_path, casing_model):
    a = spline_optimum(rx90, six_dof_path, casing_model, options=SplineOptions(solver="scipy"))
    b = spline_optimum(rx90, six_dof_path, casing_model, options=SplineOptions(solver="nlopt"))
    assert b.duration == pytest.approx(a.duration, rel=2e-3)


def _best_bzb_duration(robot, path, thermal):
    """Shortest bang-zero-bang profile under the thermal budget: search accel/decel, then vel."""
    best = np.inf
    for acc in np.linspace(20, 300, 12):
        lo, hi = 1.0, 100.0
        prof = bang_zero_bang(robot, path, MotionDescriptor(acc, hi, acc))
        if thermal.constraint(*_traces(prof))[0] <= 0:
            best = min(best, prof.duration)
            continue
        for _ in range(25):
            mid = 0.5 * (lo + hi)
            prof = bang_zero_bang(robot, path, MotionDescriptor(acc, mid, acc))
            if thermal.constraint(*_traces(prof))[0] <= 0:
                lo = mid
            else:
                hi = mid
        best = min(best, bang_zero_bang(robot, path, MotionDescriptor(acc, lo, acc)).duration)
    return best


def _traces(prof):
    s = prof.sample_grid(1e-3)
    return s.t, s.torque, s.qd


def test_optimum_beats_the_best_bang_zero_bang(rx90, axis1_path):
    th = single_axis_model(t_max=22.0)
    res = spline_optimum(rx90, axis1_path, th)
    assert res.duration < _best_bzb_duration(rx90, axis1_path, th)


def test_budget_nothing_can_meet_states_the_smallest(rx90):
    # Joint 2 holds the stretched arm and a 6 kg part: its Joule heat alone exceeds the budget.
    robot = rx90.with_payload(Payload.point_mass(6.0))
    q0, q1 = FLAT.copy(), FLAT.copy()
    q0[0], q1[0] = -0.5, 0.5
    from thermopt_core.path import LinearPath

    A = np.zeros((1, 6))
    B = np.zeros((1, 6))
    A[0, 1] = 1e-3  # 178 N·m held: ≈ 32 K of rise at rest
    th = ThermalModel(A, B, gamma=[5.0], t_amb_c=25.0, t_max_c=[50.0])
    with pytest.raises(InfeasibleBudgetError, match="smallest achievable budget") as err:
        spline_optimum(robot, LinearPath(q0, q1), th)
    assert err.value.smallest_budget is not None and err.value.smallest_budget[0] > 0
    # a resource above the smallest budget makes it feasible
    res = spline_optimum(robot, LinearPath(q0, q1), th, resource=err.value.smallest_budget * 1.5 + 1.0)
    assert res.duration > 0


def test_spline_optimum_is_within_0_1_percent_of_the_analytic_solution(rx90, axis1_path):
    """Report §6.2: the numerical scheme against §4.1 on the Rx90's axis 1 in flat configuration."""
    from thermopt_core.profiles import analytic_min_time

    a, b, c, t_max = 2e-4, 1.0, 10.0, 16.5
    J = rx90.mass_matrix(FLAT)[0, 0]
    exact = analytic_min_time(J, rx90.viscous[0], rx90.coulomb[0], a, b, c, t_max, -2.26, 2.26)
    th = single_axis_model(a, b, c, t_max)
    # The §4.1 problem has neither velocity nor torque limits; the report's spline has free end accelerations.
    res = spline_optimum(
        rx90, axis1_path, th, options=SplineOptions(velocity_limits=False, torque_limits=False)
    )
    assert res.status is SolveStatus.OPTIMAL
    assert res.duration == pytest.approx(exact.t_f, rel=1e-3)
    # the velocity profiles agree as well (the sinh/cosh shape of eq. 21)
    t = np.linspace(0, 1, 201)
    v_spline = res.profile.sample(t * res.duration).qd[:, 0]
    v_exact = exact.velocity(t * exact.t_f)
    assert np.max(np.abs(v_spline - v_exact)) < 0.02 * np.max(v_exact)


def test_limit_speedups_put_each_pieces_own_limit_rows_on_their_bound(rx90, six_dof_path):
    """_limit_speedups: scaling the whole motion by piece i's speed-up u_i brings the tightest
    velocity / torque row at piece i's points (its knots included) exactly onto its bound."""
    from thermopt_core.profiles.spline_optimum.start import _limit_speedups

    knots, h0 = _initial_shape(rx90, six_dof_path, 12)
    problem = SplineProblem(rx90, six_dof_path, None, knots)
    h = h0 * np.exp(0.2 * np.random.default_rng(4).normal(size=h0.size))
    u = _limit_speedups(problem, problem._state(h))
    nl, n, n_j = problem._n_limit, knots.size, rx90.n_joints
    blocks = problem._blocks
    for i in range(n - 1):
        con = problem._state(h / u[i]).con
        rows = [con[blocks["velocity"]]]
        rows.append(con[blocks["torque_upper"]].reshape(nl, n_j).min(axis=1))
        rows.append(con[blocks["torque_lower"]].reshape(nl, n_j).min(axis=1))
        per_point = np.min(rows, axis=0)
        mine = (problem.points.piece[:nl] == i) & (np.arange(nl) >= n)
        mine[[i, i + 1]] = True
        assert abs(per_point[mine].min()) < 1e-9
