"""The SQP of thermopt_core.profiles._sqp on small problems, and as the spline optimum's solver."""

import dataclasses
import sys

import numpy as np
import pytest

from thermopt_core.path import ViaPointPath
from thermopt_core.profiles import SolveStatus, SplineOptions, SplineProblem, spline_optimum
from thermopt_core.profiles._sqp import SQPStatus, damped_bfgs, solve_elastic_qp, solve_qp, sqp
from thermopt_core.profiles.spline_optimum.solve import _setup
from thermopt_core.profiles.spline_optimum.solvers import _Evaluator, _initial_working_set, _SplineNLP
from thermopt_core.profiles.spline_optimum.start import _initial_shape, _stretch_until_feasible
from thermopt_core.robot import Payload

from .conftest import single_axis_model


class Circle:
    """min x0 + x1 s.t. 2 − x0² − x1² ≥ 0 (optimum (−1, −1), λ = ½), optionally x0 − x1 = e_shift."""

    def __init__(self, equality: float | None = None) -> None:
        self.equality = equality

    def objective(self, x):
        return float(x[0] + x[1]), np.ones(2)

    def constraints(self, x):
        e = None if self.equality is None else np.array([x[0] - x[1] - self.equality])
        return np.array([2.0 - x @ x]), e

    def jacobians(self, x):
        je = None if self.equality is None else np.array([[1.0, -1.0]])
        return -2.0 * x[None, :], je

    def grow(self, x):
        return None


def test_qp_with_bounds_equalities_and_multipliers():
    # min ½|d|² − d0 − d1 s.t. d0 + d1 ≤ 1 (as −d0 − d1 ≥ −1), d0 − d1 = 0.2, d ≥ −1
    h, g = np.eye(2), np.array([-1.0, -1.0])
    jac, c = np.array([[-1.0, -1.0]]), np.array([1.0])
    jac_eq, eq = np.array([[1.0, -1.0]]), np.array([-0.2])
    d, lam, lam_e, flag, _ = solve_qp(h, g, jac, c, jac_eq, eq, np.full(2, -1.0))
    assert flag == 1
    np.testing.assert_allclose(d, [0.6, 0.4], atol=1e-12)
    assert lam[0] == pytest.approx(0.5, abs=1e-12)  # ≥ 0 for an active J d ≥ −c
    # stationarity: H d + g = Jᵀλ + J_eᵀλ_e
    np.testing.assert_allclose(h @ d + g, jac.T @ lam + jac_eq.T @ lam_e, atol=1e-12)


def test_inconsistent_qp_fails_and_the_elastic_one_does_not():
    h, g = np.eye(1), np.zeros(1)
    jac, c = np.array([[1.0], [-1.0]]), np.array([-2.0, -2.0])  # d ≥ 2 and d ≤ −2
    d, *_ = solve_qp(h, g, jac, c)
    assert d is None
    d, lam, _, flag, _ = solve_elastic_qp(h, g, jac, c)
    assert d is not None and flag in (1, 2)
    assert d[0] == pytest.approx(0.0, abs=1e-9)  # the slack spreads the violation evenly


def test_damped_bfgs_keeps_positive_definite_and_meets_the_secant():
    b = np.eye(3)
    s, y = np.array([1.0, 0.0, 0.0]), np.array([2.0, 1.0, 0.0])
    b1 = damped_bfgs(b, s, y)
    np.testing.assert_allclose(b1 @ s, y, atol=1e-12)  # sᵀy > 0.2 sᵀBs: undamped, secant exact
    b2 = damped_bfgs(b, s, -y)  # negative curvature: damped
    assert np.all(np.linalg.eigvalsh(b2) > 0)


@pytest.mark.parametrize("equality", [None, 0.0])
def test_small_nlp_reaches_its_known_optimum(equality):
    res = sqp(Circle(equality), np.array([0.5, 0.2]), tol=1e-12, feas_tol=1e-12)
    assert res.status is SQPStatus.OPTIMAL
    np.testing.assert_allclose(res.x, [-1.0, -1.0], atol=1e-7)
    assert res.multipliers[0] == pytest.approx(0.5, abs=1e-6)


def test_curvature_callback_gives_newton_steps():
    # The exact Lagrangian Hessian 2λI as the known part: quadratic convergence, few iterations.
    res = sqp(Circle(), np.array([0.5, 0.2]), curvature=lambda x, lam: 2 * lam[0] * np.eye(2), tol=1e-12)
    plain = sqp(Circle(), np.array([0.5, 0.2]), tol=1e-12)
    assert res.status is SQPStatus.OPTIMAL
    np.testing.assert_allclose(res.x, [-1.0, -1.0], atol=1e-8)
    assert res.iterations <= plain.iterations


class Vertex:
    """min −0.03 Σx s.t. 1 − x_i − 0.1 x_i² ≥ 0: the optimum is a vertex, every row active, at
    x_i = (√1.4 − 1) / 0.2, with a small gradient (as in a limit-bound spline problem)."""

    n = 10

    def objective(self, x):
        return float(-0.03 * x.sum()), np.full(self.n, -0.03)

    def constraints(self, x):
        return 1.0 - x - 0.1 * x * x, None

    def jacobians(self, x):
        return -np.diag(1.0 + 0.2 * x), None

    def grow(self, x):
        return None


def test_a_small_first_hessian_reaches_a_vertex_optimum_in_fewer_steps():
    # B = I keeps the steps near |∇f| = 0.03 (the run creeps towards the vertex); σI with
    # σ = |∇f| / (100 · step bound) lets the step bound (a trust region) limit them.
    x0, opt = np.zeros(Vertex.n), (np.sqrt(1.4) - 1) / 0.2
    small = sqp(Vertex(), x0, tol=1e-12, feas_tol=1e-12, max_step=0.3, hessian0=0.03 / 30)
    assert small.status is SQPStatus.OPTIMAL
    np.testing.assert_allclose(small.x, opt, atol=1e-9)
    assert small.iterations <= 10
    unit = sqp(Vertex(), x0, tol=1e-12, feas_tol=1e-12, max_step=0.3, max_iter=30)
    assert unit.status is SQPStatus.ITERATION_LIMIT  # still creeping after 30 steps


def test_iteration_limit_is_reported():
    res = sqp(Circle(), np.array([0.5, 0.2]), tol=1e-14, max_iter=2)
    assert res.status is SQPStatus.ITERATION_LIMIT and res.iterations == 2


def test_spline_optimum_reports_the_iteration_limit(rx90, six_dof_path, casing_model):
    res = spline_optimum(
        rx90, six_dof_path, casing_model, options=SplineOptions(limit_bound_knots=0, max_iter=2)
    )
    # stopped early; if time was then stretched the status says repaired, the solver's is kept
    assert res.info["solver_status"] == "iteration_limit"
    assert res.status is (SolveStatus.REPAIRED if res.stretch > 1 else SolveStatus.ITERATION_LIMIT)
    # the best feasible point so far (here the start), densely re-checked (and stretched if needed)
    assert res.duration <= res.initial_duration * 1.01


@pytest.mark.parametrize("solver", ["sqp", "scipy"])
def test_more_equalities_than_free_directions_stop_with_a_status(rx90, six_dof_path, casing_model, solver):
    """3 knots with zero end accelerations: DAQP refuses the sub-problem and SciPy's SLSQP
    diverges; the result is the feasible start with a status saying so, no exception."""
    opt = SplineOptions(limit_bound_knots=0, knots=3, zero_end_acceleration=True, solver=solver)
    res = spline_optimum(rx90, six_dof_path, casing_model, options=opt)
    assert res.status is SolveStatus.SOLVER_STOPPED and "SLSQP" in res.info["solver_message"]
    assert np.isfinite(res.duration) and res.duration <= res.initial_duration * 1.01


@pytest.mark.slow
def test_two_hundred_knots_need_no_slsqp_fallback(rx90, six_dof_path, casing_model):
    """At 200 knots DAQP used to give up on a sub-problem (exit flag 4) with equal-time knots;
    with the nested knots the own SQP solves it, to SciPy's SLSQP optimum."""
    robot = rx90.with_payload(Payload.point_mass(6.0))
    ours = spline_optimum(
        robot, six_dof_path, casing_model, options=SplineOptions(limit_bound_knots=0, knots=200)
    )
    ref = spline_optimum(
        robot,
        six_dof_path,
        casing_model,
        options=SplineOptions(limit_bound_knots=0, knots=200, solver="scipy"),
    )
    assert ours.info["slsqp_fallbacks"] == 0
    assert ours.status is SolveStatus.OPTIMAL
    assert ours.duration <= ref.duration * (1 + 1e-6)


def test_a_stopped_sqp_hands_over_to_slsqp(rx90, six_dof_path, casing_model, monkeypatch):
    """When the own SQP stops early (a sub-problem DAQP cannot solve, a failed line search),
    SciPy's SLSQP takes over from its iterate: the result is the SLSQP optimum, counted."""
    solve_mod = sys.modules["thermopt_core.profiles.spline_optimum.solve"]
    real = solve_mod._solve_own
    calls = {"n": 0}

    def stops_once(problem, rows, h, h_min, opt, *rest):
        calls["n"] += 1
        if calls["n"] > 1:
            return real(problem, rows, h, h_min, opt, *rest)
        out = real(problem, rows, h, h_min, dataclasses.replace(opt, max_iter=2), *rest)
        return (*out[:3], SolveStatus.SOLVER_STOPPED, "stopped (test)", out[5])

    monkeypatch.setattr(solve_mod, "_solve_own", stops_once)
    ours = spline_optimum(rx90, six_dof_path, casing_model, options=SplineOptions(limit_bound_knots=0))
    monkeypatch.undo()
    ref = spline_optimum(
        rx90, six_dof_path, casing_model, options=SplineOptions(limit_bound_knots=0, solver="scipy")
    )
    assert ours.info["slsqp_fallbacks"] == 1 and calls["n"] >= 1
    assert ours.status is SolveStatus.OPTIMAL
    assert ours.duration == pytest.approx(ref.duration, rel=1e-5)


def _via(path):
    return ViaPointPath(np.vstack([path.start, [0.2, 0.0, -1.1, -0.1, 0.9, 0.4], path.end]))


@pytest.mark.parametrize(
    ("case", "options"),
    [
        ("six_dof", {"knots": 10}),
        ("six_dof", {"knots": 30}),
        ("six_dof", {"knots": 60}),
        ("six_dof", {"zero_end_acceleration": True}),
        ("six_dof", {"quadrature": "trapezoid"}),
        ("six_dof_6kg", {}),
        ("via", {}),
        ("no_thermal", {}),
        ("axis1", {"knots": 100, "velocity_limits": False, "torque_limits": False}),
    ],
)
def test_own_sqp_matches_slsqp(rx90, six_dof_path, axis1_path, casing_model, case, options):
    robot, path, thermal = rx90, six_dof_path, casing_model
    if case == "six_dof_6kg":
        robot = rx90.with_payload(Payload.point_mass(6.0))
    elif case == "via":
        path = _via(six_dof_path)
    elif case == "no_thermal":
        thermal = None
    elif case == "axis1":
        path, thermal = axis1_path, single_axis_model()
    ours = spline_optimum(robot, path, thermal, options=SplineOptions(limit_bound_knots=0, **options))
    ref = spline_optimum(
        robot, path, thermal, options=SplineOptions(limit_bound_knots=0, solver="scipy", **options)
    )
    assert ours.status is SolveStatus.OPTIMAL, ours.info
    # equal within 1e-6, or shorter (both are densely re-checked feasible)
    assert ours.duration <= ref.duration * (1 + 1e-6)
    assert ours.duration >= ref.duration * (1 - 1e-5)
    assert ours.iterations <= ref.iterations + 5


def test_finite_difference_gauss_newton_matches_the_analytic_one(rx90, six_dof_path, casing_model):
    opt = SplineOptions(limit_bound_knots=0)
    problem, h0 = _setup(rx90, six_dof_path, casing_model, None, opt)
    h, _ = _stretch_until_feasible(problem, h0)
    rows = _initial_working_set(problem, problem._state(h))
    out = {}
    for gradient in ("analytic", "finite-difference"):
        ev = _Evaluator(problem, gradient, rows)
        ev.col_scale = h
        ev.jacobian(h)
        lam = np.linspace(0.2, 1.0, ev.plan.thermal.size)
        out[gradient] = ev.gauss_newton(h, lam)
    a, f = out["analytic"], out["finite-difference"]
    assert np.all(np.linalg.eigvalsh(a) >= -1e-12 * np.abs(a).max())  # a sum of squares
    np.testing.assert_allclose(f, a, atol=1e-5 * np.abs(a).max())


def test_working_set_grows_inside_the_sqp(rx90, six_dof_path, casing_model):
    knots, h0 = _initial_shape(rx90, six_dof_path, 30)
    problem = SplineProblem(rx90, six_dof_path, casing_model, knots, None, SplineOptions(limit_bound_knots=0))
    h, _ = _stretch_until_feasible(problem, h0)
    rows = np.zeros(problem._n_con, dtype=bool)
    rows[problem._blocks["thermal"]] = True  # thermal rows only: the limits must join
    nlp = _SplineNLP(problem, "analytic", rows, h)
    x0 = np.ones(h.size)
    res = sqp(nlp, x0, lower=np.full(h.size, 1e-4), curvature=nlp.curvature, tol=1e-9, feas_tol=1e-9)
    assert res.status is SQPStatus.OPTIMAL
    assert nlp.grew >= 1 and nlp.ev.rows.sum() > rows.sum()
    assert problem._state(res.x * h).con.min() >= -1e-9  # every constraint, not only the set's


def test_equalities_beyond_the_step_bound_are_relaxed_in_elastic_mode():
    """e + J_e d = 0 needs d0 = 2 with |d| ≤ 0.5: the QP is infeasible, the elastic one (its
    equalities relaxed too) steps as far towards the equality as the bound lets."""
    h, g = np.eye(2), np.zeros(2)
    jac, c = np.array([[0.0, 1.0]]), np.array([1.0])  # d1 ≥ −1, inactive
    jac_eq, eq = np.array([[1.0, 0.0]]), np.array([-2.0])
    box = np.full(2, 0.5)
    d, *_ = solve_qp(h, g, jac, c, jac_eq, eq, -box, None, box)
    assert d is None
    d, _, _, flag, _ = solve_elastic_qp(h, g, jac, c, jac_eq, eq, -box, box)
    assert flag in (1, 2)
    np.testing.assert_allclose(d, [0.5, 0.0], atol=1e-9)


def test_a_start_far_from_the_equalities_with_a_small_step_bound_still_converges():
    """A start missing the equality by 6 with steps bounded to 0.05 (the spline's zero end
    accelerations from a start that misses them): the SQP used to stop with an infeasible
    sub-problem (a hand-over to SLSQP); elastic steps reach the known optimum."""
    res = sqp(Circle(0.0), np.array([3.0, -3.0]), tol=1e-12, feas_tol=1e-12, max_step=0.05)
    assert res.status is SQPStatus.OPTIMAL, res.message
    np.testing.assert_allclose(res.x, [-1.0, -1.0], atol=1e-7)


def test_zero_end_accelerations_on_a_generated_via_motion_need_no_slsqp_fallback(rx90):
    """A generated via motion (seed 15151) with zero end accelerations at 30 knots: the start
    misses the end-acceleration equalities by more than the step bound reaches, and DAQP called
    the sub-problem infeasible (exit flag −1), a hand-over to SLSQP (37 of 480 such solves on
    three seeds). Elastic equalities keep the own SQP going, to an optimum no longer than
    SLSQP's (to 1e-6)."""
    from thermopt_core.path.generate import random_motions
    from thermopt_core.thermal.defaults import default_thermal_model

    casing_model = default_thermal_model()
    motion = random_motions(rx90, 40, 15151)[33]
    robot = motion.robot(rx90)
    opt = SplineOptions(limit_bound_knots=0, knots=30, zero_end_acceleration=True)
    ours = spline_optimum(robot, motion.path, casing_model, None, opt)
    ref = spline_optimum(robot, motion.path, casing_model, None, dataclasses.replace(opt, solver="scipy"))
    assert ours.info["slsqp_fallbacks"] == 0
    assert ours.status is SolveStatus.OPTIMAL
    assert ours.duration <= ref.duration * (1 + 1e-6)
