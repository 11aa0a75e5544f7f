"""Each constraint strategy around NLopt's NEWUOA on small problems with known optima."""

import numpy as np
import pytest

from thermopt_core.optimize import STRATEGIES, InnerSolverSettings, make_strategy, penalty_method

LOWER, UPPER = np.full(3, -3.0), np.full(3, 3.0)
X0 = np.array([0.0, 0.0, 0.5])


def linear_problem(x):
    """min (x0−2)² + (x1−1)² + ½(x2−0.2)² s.t. x0 + x1 ≤ 1, x2 ≥ 0.1: optimum (1, 0, 0.2), λ = (2, 0)."""
    f = (x[0] - 2) ** 2 + (x[1] - 1) ** 2 + 0.5 * (x[2] - 0.2) ** 2
    return f, np.array([x[0] + x[1] - 1.0, 0.1 - x[2]])


def circle_problem(x):
    """The same cost inside the unit disc: optimum (2, 1)/√5 on a curved boundary."""
    f = (x[0] - 2) ** 2 + (x[1] - 1) ** 2 + 0.5 * (x[2] - 0.2) ** 2
    return f, np.array([x[0] ** 2 + x[1] ** 2 - 1.0, 0.1 - x[2]])


def _solve(problem, name, solver="newuoa"):
    kwargs = {"k": 10.0} if name == "exponential" else {}
    return penalty_method(
        problem,
        X0,
        LOWER,
        UPPER,
        make_strategy(name, 2, **kwargs),
        InnerSolverSettings(solver=solver, rho_end=1e-7),
        max_evaluations=5000,
    )


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_every_strategy_solves_the_linear_problem_to_1e_4(name):
    res = _solve(linear_problem, name)
    np.testing.assert_allclose(res.x_final, [1.0, 0.0, 0.2], atol=1e-4)
    assert res.x_best is not None and np.all(linear_problem(res.x_best)[1] <= 0)
    if make_strategy(name, 2).exact:
        # the exterior quadratic penalty approaches from outside: its feasible points are early ones
        np.testing.assert_allclose(res.x_best, [1.0, 0.0, 0.2], atol=1e-3)


@pytest.mark.parametrize("name", ["augmented-lagrangian", "exponential"])
@pytest.mark.parametrize("solver", ["newuoa", "bobyqa"])
def test_multiplier_methods_solve_the_curved_problem_to_1e_4(name, solver):
    """On a curved boundary the quadratic and ℓ1 merits form a narrow curved valley (report §5.2)."""
    res = _solve(circle_problem, name, solver)
    np.testing.assert_allclose(res.x_final, [2 / np.sqrt(5), 1 / np.sqrt(5), 0.2], atol=1e-4)


@pytest.mark.parametrize("solver", ["cobyla", "cobyqa"])
def test_solvers_with_native_constraints(solver):
    res = _solve(circle_problem, "quadratic", solver)
    np.testing.assert_allclose(res.x_best[:2], [2 / np.sqrt(5), 1 / np.sqrt(5)], atol=1e-4)


def test_augmented_lagrangian_finds_the_multiplier():
    s = make_strategy("augmented-lagrangian", 2)
    penalty_method(
        linear_problem, X0, LOWER, UPPER, s, InnerSolverSettings(rho_end=1e-7), max_evaluations=5000
    )
    np.testing.assert_allclose(s.lam, [2.0, 0.0], atol=1e-2)


def test_budget_stops_the_run_and_keeps_the_best_feasible_point():
    res = penalty_method(
        linear_problem, X0, LOWER, UPPER, make_strategy("augmented-lagrangian", 2), max_evaluations=40
    )
    assert len(res.evaluations) == 40 and "budget" in res.stop_reason
    feas = [e for e in res.evaluations if np.all(e.c <= 0)]
    assert res.f_best == min(e.f for e in feas)


def test_candidates_stay_inside_the_bounds():
    seen = []

    def spy(x):
        seen.append(x.copy())
        return linear_problem(x)

    penalty_method(
        spy, X0, np.array([0.5, -0.5, 0.0]), np.array([1.5, 0.5, 1.0]), make_strategy("quadratic", 2)
    )
    seen = np.array(seen)
    assert np.all(seen >= [0.5, -0.5, 0.0]) and np.all(seen <= [1.5, 0.5, 1.0])


def test_unknown_strategy_is_refused():
    with pytest.raises(ValueError, match="penalty"):
        make_strategy("barrier", 1)


def test_a_start_on_the_bounds_gets_a_full_size_first_design():
    """A limit-bound start (every speed within 1e-4 of its 100 %) must not shrink NEWUOA's first
    steps to the room left: on a noisy cell those points measure the same as the start and the
    run crawls (the bzb stall of generated_19). Each coordinate's first probes reach rho·span
    into the box, none outside it, and the optimum inside is still found."""
    seen = []
    lower, upper = np.zeros(3), np.full(3, 10.0)

    def spy(x):
        seen.append(x.copy())
        # optimum (9, 8, 7) inside the box; its constraint x0 + x1 ≤ 17 binding there
        f = (x[0] - 9.5) ** 2 + (x[1] - 8.5) ** 2 + (x[2] - 7.0) ** 2
        return f, np.array([x[0] + x[1] - 17.0])

    x0 = upper - np.array([1e-4, 0.0, 1e-4])
    inner = InnerSolverSettings(rho_begin=0.1, rho_end=1e-7)
    res = penalty_method(
        spy, x0, lower, upper, make_strategy("augmented-lagrangian", 1), inner, max_evaluations=3000
    )
    design = np.array(seen[: 2 * 3 + 1])
    assert np.all(np.ptp(design, axis=0) >= 0.1 * 10.0 - 1e-9)
    assert np.all(np.array(seen) >= lower) and np.all(np.array(seen) <= upper)
    np.testing.assert_allclose(res.x_final, [9.0, 8.0, 7.0], atol=1e-4)


def test_a_non_finite_point_from_the_solver_ends_the_run_with_a_reason():
    """Review 16: an external cell's torque of 1e30 N·m led NEWUOA to NaN, and the job failed 19
    cycles later building a descriptor from it (a pydantic error, no result). The bridge now ends
    the solver's run there, its best point standing."""
    import threading

    import numpy as np

    from thermopt_core.optimize.bridge import SolverBridge, SolverFinished

    bridge = SolverBridge(np.zeros(2), -np.ones(2), np.ones(2), strategy=None, inner=None)
    bridge._thread = threading.Thread(target=lambda: None)  # as if started: ask() reads the queue
    bridge._requests.put(np.array([0.1, np.nan]))
    with pytest.raises(SolverFinished, match="not finite"):
        bridge.ask()
    assert "not finite" in bridge.stop_reason
