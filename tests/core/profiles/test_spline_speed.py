"""The fast paths of spline_optimum: they must compute the same problem as the plain formulas."""

import time

import numpy as np
import pytest

from thermopt_core.path import LinearPath, ViaPointPath, path_coefficients
from thermopt_core.profiles import SolveStatus, SplineOptions, SplineProblem, spline_optimum
from thermopt_core.profiles.spline_optimum.coefficients import _CoefficientSplines
from thermopt_core.profiles.spline_optimum.solvers import _Evaluator, _initial_working_set
from thermopt_core.profiles.spline_optimum.start import (
    _dichotomy,
    _initial_shape,
    _restore_feasibility,
    _stretch_until_feasible,
)

from .conftest import FLAT

VIA = np.array(
    [[-1.0, 0.3, -1.6, 0.2, 0.5, -1.0], [0.2, 0.0, -1.1, -0.1, 0.9, 0.4], [1.2, -0.2, -0.9, -0.5, 1.0, 1.5]]
)


def _exact(robot, path, lam):
    c = path_coefficients(robot, path, lam)
    return np.vstack([c.m.T, c.c.T, c.g.T])


def _problem(robot, path, thermal, knots=30, **opts):
    k, h0 = _initial_shape(robot, path, knots)
    return SplineProblem(robot, path, thermal, k, None, SplineOptions(knots=knots, **opts)), h0


@pytest.mark.parametrize("knots", [30, 10, 3])
def test_piecewise_polynomial_coefficients_match_rnea(rx90, six_dof_path, casing_model, knots):
    problem, h0 = _problem(rx90, six_dof_path, casing_model, knots)
    rng = np.random.default_rng(0)
    s = problem._state(h0 * rng.uniform(0.8, 1.3, h0.size))
    lam = np.clip(s.lam, 0, 1)
    v, aux = problem._coef(lam)
    exact = _exact(rx90, six_dof_path, lam)
    assert np.max(np.abs(v - exact)) <= 1e-12 * np.max(np.abs(exact))
    # λ-derivatives against central differences of direct RNEA (exact for a polynomial: ~1e-8)
    eps = 1e-6
    fd = (_exact(rx90, six_dof_path, lam + eps) - _exact(rx90, six_dof_path, lam - eps)) / (2 * eps)
    dv = problem._coef.derivative(aux)
    inner = (lam > eps) & (lam < 1 - eps)
    assert np.max(np.abs(dv - fd)[:, inner]) <= 1e-7 * np.max(np.abs(fd))


def test_points_outside_their_piece_use_the_global_interpolant(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    lam = np.clip(problem._state(h0).lam, 0, 1)
    lam[-1] = 0.5  # a Gauss node of the last piece far outside it
    v, aux = problem._coef(lam)
    assert aux[0] is None
    exact = _exact(rx90, six_dof_path, lam)
    assert np.max(np.abs(v - exact)) <= 1e-9 * np.max(np.abs(exact))
    assert problem._coef.derivative(aux).shape == v.shape


def test_via_point_interpolant_splits_at_the_via_knots(rx90):
    path = ViaPointPath(VIA)
    lam = np.random.default_rng(1).uniform(0, 1, 500)
    spline = _CoefficientSplines(rx90, path, 401)
    v, _ = spline(lam)
    exact = _exact(rx90, path, lam)
    # one C² spline across the knots was ~1e-4 off near them
    assert np.max(np.abs(v - exact)) <= 1e-8 * np.max(np.abs(exact))


@pytest.mark.parametrize("which", ["straight", "via", "no_thermal"])
def test_time_scaling_closed_form_matches_evaluation(rx90, six_dof_path, casing_model, which):
    path = ViaPointPath(VIA) if which == "via" else six_dof_path
    problem, h0 = _problem(rx90, path, None if which == "no_thermal" else casing_model)
    h = h0 * np.random.default_rng(2).uniform(0.8, 1.3, h0.size)
    min_con = problem._scaled(problem._state(h))
    for k in (0.3, 0.9, 1.0, 1.7, 40.0):
        assert min_con(k) == pytest.approx(problem._state(k * h).con.min(), abs=1e-12)


def test_stretch_lands_on_the_boundary_of_the_direct_dichotomy(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    h, evals = _stretch_until_feasible(problem, h0)
    lo, hi = _dichotomy(lambda k: problem.feasible(k * h0), 1e-6)
    k = h.sum() / h0.sum()
    assert hi <= k <= hi * (1 + 1.1e-3)
    assert problem.feasible(h) and not problem.feasible(h / (1 + 1.1e-3))
    assert evals <= 3


def test_restoration_stretches_a_barely_infeasible_point_minimally(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    lo, hi = _dichotomy(lambda k: problem.feasible(k * h0), 1e-9)
    s = problem._state(lo * h0)  # just across the boundary
    assert -1e-5 <= s.con.min() < 0
    fixed = _restore_feasibility(problem, s)
    assert fixed is not None and problem.feasible(fixed)
    assert fixed.sum() / (lo * h0.sum()) - 1 <= 1e-6
    assert _restore_feasibility(problem, problem._state(lo * h0 / 2)) is None  # far off: not repaired


def test_jacobian_of_a_row_subset_with_column_scale(rx90, casing_model):
    q0, q1 = FLAT.copy(), FLAT.copy()
    q0[:3], q1[:3] = [-1.0, -1.2, 1.0], [0.8, -0.6, 1.6]
    problem, h0 = _problem(rx90, LinearPath(q0, q1), casing_model, 12, zero_end_acceleration=True)
    rng = np.random.default_rng(3)
    h = h0 * rng.uniform(0.8, 1.5, h0.size)
    rows = rng.uniform(size=problem.evaluate(h, False)[1].size) < 0.4
    scale = rng.uniform(0.5, 2.0, h.size)
    jac, jac_eq = problem._jacobian(problem._state(h), problem._plan(rows), scale)
    full = problem.evaluate(h)
    np.testing.assert_allclose(jac, full[3][rows] * scale, rtol=1e-12, atol=1e-14 * np.abs(jac).max())
    np.testing.assert_allclose(jac_eq, full[4] * scale, rtol=1e-12, atol=1e-14 * np.abs(jac_eq).max())


def test_evaluator_computes_jacobians_only_when_asked(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    rows = _initial_working_set(problem, problem._state(h0))
    calls = {"jac": 0}
    real = problem._jacobian

    def counting(*a, **k):
        calls["jac"] += 1
        return real(*a, **k)

    problem._jacobian = counting
    ev = _Evaluator(problem, "analytic", rows)
    for k in (1.0, 1.1, 1.2):
        ev.con(k * h0)
    assert calls["jac"] == 0
    ev.jacobian(1.2 * h0)
    ev.jacobian(1.2 * h0)
    assert calls["jac"] == 1


@pytest.mark.slow
def test_analytic_jacobian_is_much_cheaper_than_finite_differences(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    rows = _initial_working_set(problem, problem._state(h0))

    def best_of(gradient, repeat=5):
        out = np.inf
        for _ in range(repeat):
            ev = _Evaluator(problem, gradient, rows)
            t = time.perf_counter()
            ev.jacobian(h0)
            out = min(out, time.perf_counter() - t)
        return out

    assert best_of("finite-difference") / best_of("analytic") >= 5


@pytest.mark.slow
def test_finite_difference_gradients_reach_the_same_optimum(rx90, six_dof_path, casing_model):
    res = {
        g: spline_optimum(rx90, six_dof_path, casing_model, options=SplineOptions(gradient=g))
        for g in ("analytic", "finite-difference")
    }
    assert all(r.status is SolveStatus.OPTIMAL for r in res.values())
    # the same optimum (before the dense re-check's stretch, ~1e-9 here)
    before = [r.duration / r.stretch_after_verify for r in res.values()]
    assert before[0] == pytest.approx(before[1], rel=1e-6)


@pytest.mark.parametrize("which", ["straight", "via"])
def test_limit_state_and_slack_match_the_full_state(rx90, six_dof_path, casing_model, which):
    path = ViaPointPath(VIA) if which == "via" else six_dof_path
    problem, h0 = _problem(rx90, path, casing_model)
    h = h0 * np.random.default_rng(4).uniform(0.8, 1.3, h0.size)
    full, lim = problem._state(h), problem._limit_state(h)
    nl = problem._n_limit
    for name in ("lam", "ld", "ldd"):
        np.testing.assert_allclose(getattr(lim, name), getattr(full, name)[:nl], rtol=1e-14, atol=1e-14)
    for name in ("m", "c", "tau_c", "visc_dq"):
        np.testing.assert_allclose(getattr(lim, name), getattr(full, name)[:, :nl], rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(lim.kappa, full.kappa, rtol=1e-14)
    # the slack per limit point: the smallest of its velocity and torque rows in the full c
    b, n_j = problem._blocks, rx90.n_joints
    worst = np.minimum(
        full.con[b["velocity"]],
        np.minimum(full.con[b["torque_upper"]], full.con[b["torque_lower"]]).reshape(nl, n_j).min(axis=1),
    )
    np.testing.assert_allclose(problem._limit_slack(h), worst, rtol=0, atol=1e-13)


@pytest.mark.parametrize("which", ["straight", "via"])
def test_jacobian_without_thermal_rows_matches_central_differences(rx90, six_dof_path, casing_model, which):
    path = ViaPointPath(VIA) if which == "via" else six_dof_path
    problem, h0 = _problem(rx90, path, casing_model, 12)
    rng = np.random.default_rng(5)
    h = h0 * rng.uniform(0.8, 1.4, h0.size)
    rows = rng.uniform(size=problem._n_con) < 0.5
    rows[problem._blocks["thermal"]] = False
    plan = problem._plan(rows)
    assert plan.n_points == problem._n_limit  # the partials at the limit points only
    scale = rng.uniform(0.5, 2.0, h.size)
    jac, _ = problem._jacobian(problem._state(h), plan, scale)
    fd = np.empty_like(jac)
    for k in range(h.size):
        e = np.zeros_like(h)
        e[k] = 1e-6 * h[k]
        fd[:, k] = (problem._state(h + e).con[rows] - problem._state(h - e).con[rows]) / (2 * e[k]) * scale[k]
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_gauss_newton_term_is_zero_without_thermal_multipliers(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    rows = np.ones(problem._n_con, dtype=bool)
    ev = _Evaluator(problem, "analytic", rows)
    ev.jacobian(h0)
    n_th = ev.plan.thermal.size
    assert not np.any(ev.gauss_newton(h0, np.zeros(n_th)))
    assert np.any(ev.gauss_newton(h0, np.full(n_th, 0.5)))


def test_far_thermal_rows_start_outside_the_working_set(rx90, six_dof_path, casing_model):
    problem, h0 = _problem(rx90, six_dof_path, casing_model)
    thermal_rows = problem._blocks["thermal"]
    far = problem.rebound(casing_model, np.full(casing_model.n_points, 1e6))  # a huge allowance
    h, _ = _stretch_until_feasible(far, h0)
    assert not _initial_working_set(far, far._state(h))[thermal_rows].any()
    # without the allowance the budget binds, and the thermal rows are in
    h, _ = _stretch_until_feasible(problem, h0)
    assert _initial_working_set(problem, problem._state(h))[thermal_rows].any()
    # the optimum with the far rows left out still satisfies them (they are re-checked)
    res = spline_optimum(rx90, six_dof_path, casing_model, np.full(casing_model.n_points, 1e6))
    assert res.status is SolveStatus.OPTIMAL
    assert np.all(res.heat - casing_model.budget_rate * res.duration <= 1e6)
