"""Issue 15, nested refinement: a solve at more knots started from the optimum at fewer never ends
longer (exactly), its start is the previous function itself, and every result passes the
independent verifier (tests/core/profiles/independent.py)."""

import numpy as np
import pytest

from thermopt_core.errors import InvalidInput
from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SolveStatus, SplineOptions, spline_optimum
from thermopt_core.profiles.spline import SplineTimeLaw
from thermopt_core.profiles.spline_optimum import refine
from thermopt_core.profiles.spline_optimum.knots import knot_placement
from thermopt_core.profiles.spline_optimum.refine import (
    carried_points,
    re_expressed,
    spline_refined,
    spline_refinements,
)
from thermopt_core.thermal.defaults import default_thermal_model

from .independent import verify, worst


@pytest.fixture(scope="module")
def thermal():
    return default_thermal_model()


@pytest.fixture(scope="module")
def motions(rx90, thermal):
    """random_motions(rx90, 8, seed=303) as (label, robot, path, resource): 00 straight and
    thermally bound, 04 through 3 via points (its independent t_f rose 25 → 26 and 33 → 34 knots),
    05 through 4."""
    out = []
    for m in random_motions(rx90, 8, seed=303):
        robot = m.robot(rx90)
        out.append((m.label, robot, m.path, thermal_resource(robot, m, thermal)))
    return out


def _same_function(a: SplineTimeLaw, b: SplineTimeLaw, samples: int = 20001) -> tuple[float, float, float]:
    """max |Δλ|, max |Δλ̇|·t_f, max |Δλ̈| / max |λ̈| of two laws on a grid over a's duration."""
    t = np.linspace(0.0, a.duration, samples)
    (la, da, aa), (lb, db, ab) = a.evaluate(t), b.evaluate(t)
    return (
        float(np.max(np.abs(la - lb))),
        float(np.max(np.abs(da - db)) * a.duration),
        float(np.max(np.abs(aa - ab)) / np.max(np.abs(aa))),
    )


@pytest.mark.parametrize("index", [0, 4])
def test_re_expressed_law_is_the_previous_function(motions, thermal, index):
    _, robot, path, p = motions[index]
    res = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=8))
    law = res.profile.time_law
    for n in (9, 15, 40):
        knots = knot_placement(robot, path, n)[0]
        assert np.all(np.isin(law.knots, knots))  # nested
        finer = SplineTimeLaw(knots, re_expressed(law, knots))
        assert finer.knots.size > law.knots.size
        d_lam, d_rate, d_acc = _same_function(law, finer)
        assert d_lam <= 1e-12 and d_rate <= 1e-10 and d_acc <= 1e-9, (n, d_lam, d_rate, d_acc)
        assert finer.duration <= law.duration
        assert finer.duration == pytest.approx(law.duration, rel=1e-14)


def test_re_expressed_rejects_knots_that_are_not_nested(motions, thermal):
    _, robot, path, p = motions[4]
    law = spline_optimum(
        robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=8)
    ).profile.time_law
    knots = knot_placement(robot, path, 15)[0]
    with pytest.raises(InvalidInput, match="not nested"):
        re_expressed(law, np.delete(knots, np.flatnonzero(np.isin(knots, law.knots))[3]))
    with pytest.raises(InvalidInput, match="not nested"):
        re_expressed(law, knots + 1e-9 * (knots > 0) * (knots < 1))


def _check_chain(robot, path, thermal, p, counts, results, verify_all=False):
    tf = [r.duration for r in results]
    assert all(b <= a for a, b in zip(tf, tf[1:], strict=False)), tf  # exactly, no tolerance
    for n_prev, n, prev, r in zip(counts, counts[1:], results, results[1:], strict=False):
        assert r.info["refined_from"] == n_prev
        assert r.profile.time_law.knots.size - prev.profile.time_law.knots.size == n - n_prev
        if r.info["kept_previous"]:
            # the previous law itself on the finer knots, never claimed optimal, densely re-checked
            assert r.status is not SolveStatus.OPTIMAL
            assert r.info["kept_passes_dense_check"]
            d_lam, d_rate, _ = _same_function(prev.profile.time_law, r.profile.time_law)
            assert d_lam <= 1e-12 and d_rate <= 1e-10
        elif r.status is SolveStatus.OPTIMAL:
            assert r.stretch == 1.0
    for r in results if verify_all else [results[-1]] + [r for r in results if r.info.get("kept_previous")]:
        v = verify(robot, path, thermal, r.profile.time_law, p)
        assert worst(v) <= 1e-6, v


@pytest.mark.parametrize(
    ("index", "counts"),
    [(4, [8, 16, 25, 26, 33, 34]), (0, [8, 15, 30]), (5, [8, 12, 20])],
)
def test_chained_duration_never_increases(motions, thermal, index, counts):
    _, robot, path, p = motions[index]
    results = spline_refinements(robot, path, thermal, p, counts)
    assert len(results) == len(counts)
    assert "refined_from" not in results[0].info  # the first is an independent solve
    _check_chain(robot, path, thermal, p, counts, results, verify_all=True)


def test_carried_check_points_are_the_same_instants(motions, thermal):
    _, robot, path, p = motions[4]
    prev = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=8))
    law, tau = prev.profile.time_law, prev.info["check_points"]
    assert tau.shape[0] == law.h.size and tau.shape[1] > 2  # check points were added where limits bind
    knots = knot_placement(robot, path, 12)[0]
    h = re_expressed(law, knots)
    new = carried_points(law, tau, h, knots)
    assert new.shape == (knots.size - 1, tau.shape[1])
    assert np.all((new > 0) & (new < 1)) and np.all(np.diff(new, axis=1) > 0)
    old_t = (law.times[:-1, None] + tau * law.h[:, None]).ravel()
    new_t = (np.concatenate([[0.0], np.cumsum(h)])[:-1, None] + new * h[:, None]).ravel()
    gap = np.min(np.abs(new_t[None, :] - old_t[:, None]), axis=1)
    assert np.max(gap) <= 1e-12 * law.duration  # every old check point is one of the new ones


def test_chain_with_carried_check_points_never_lengthens(motions, thermal, monkeypatch):
    _, robot, path, p = motions[4]
    counts = [8, 12, 16]
    calls = []

    def counted(*args):
        calls.append(args[1].shape)
        return carried_points(*args)

    monkeypatch.setattr(refine, "carried_points", counted)
    results = spline_refinements(robot, path, thermal, p, counts, carry_points=True)
    assert len(calls) == len(counts) - 1
    assert results[1].info["check_points"].shape[1] >= results[0].info["check_points"].shape[1]
    _check_chain(robot, path, thermal, p, counts, results)


def test_a_kept_previous_law_is_reported_as_such(motions, thermal, monkeypatch):
    _, robot, path, p = motions[4]
    prev = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=10))
    monkeypatch.setattr(refine, "_acceptable", lambda *args: False)  # the refined solve "ends longer"
    r = spline_refined(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=14), prev)
    assert r.info["kept_previous"] and r.info["refined_from"] == 10
    assert r.info["attempt"]["duration"] > 0
    assert r.status is SolveStatus.SOLVER_STOPPED and r.profile.status == "solver_stopped"
    assert "10-knot law kept" in r.info["solver_message"]
    assert r.duration <= prev.duration
    assert r.info["kept_passes_dense_check"] and r.info["dense_check"]["torque"] <= 1e-9
    _check_chain(robot, path, thermal, p, [10, 14], [prev, r], verify_all=True)


def test_refinement_rejects_what_is_not_a_refinement(motions, thermal):
    _, robot, path, p = motions[4]
    prev = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=12))
    with pytest.raises(InvalidInput, match="more than the previous 12"):
        spline_refined(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=12), prev)
    with pytest.raises(InvalidInput, match="not nested"):
        spline_refined(
            robot, motions[5][2], thermal, None, SplineOptions(limit_bound_knots=0, knots=20), prev
        )
    with pytest.raises(InvalidInput, match="strictly increasing"):
        spline_refinements(robot, path, thermal, p, [8, 8, 12])
    with pytest.raises(InvalidInput, match="SplineResult"):
        spline_refined(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=20), prev.profile)
    with pytest.raises(InvalidInput, match="another thermal resource"):
        spline_refined(robot, path, thermal, 0.9 * p, SplineOptions(limit_bound_knots=0, knots=20), prev)


def test_a_previous_law_over_this_problems_limits_is_never_returned(motions, thermal, monkeypatch):
    """Kept only if it passes the finer problem's own dense check: the torque-bound optimum for a
    3 kg part, refined for a 12 kg one, is refused naming ``previous``, not returned as an answer."""
    from thermopt_core.robot import Payload

    _, robot, path, p = motions[4]  # 3 kg, limit-bound
    prev = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=10))
    heavier = robot.with_payload(Payload(mass=12.0, com=(0.0, 0.0, 0.05)))
    monkeypatch.setattr(refine, "_acceptable", lambda *args: False)
    with pytest.raises(InvalidInput, match="previous: its law fails"):
        spline_refined(heavier, path, thermal, p, SplineOptions(limit_bound_knots=0, knots=14), prev)


@pytest.mark.slow
def test_chained_sweep_of_every_count_never_increases(motions, thermal):
    """Every count 8…40 on the 8 motions of seed 303 (independently solved, t_f rose twice there)."""
    counts = list(range(8, 41))
    for _, robot, path, p in motions:
        results = spline_refinements(robot, path, thermal, p, counts)
        _check_chain(robot, path, thermal, p, counts, results)


def _generated(rx90, thermal, count, seed):
    for m in random_motions(rx90, count, seed=seed):
        robot = m.robot(rx90)
        yield m.label, robot, m.path, thermal_resource(robot, m, thermal)


def test_chained_duration_never_increases_on_other_generated_motions(rx90, thermal):
    counts = [8, 15, 30]
    for _, robot, path, p in _generated(rx90, thermal, 4, 404):
        results = spline_refinements(robot, path, thermal, p, counts)
        _check_chain(robot, path, thermal, p, counts, results, verify_all=True)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7, 11])
def test_chained_duration_never_increases_up_to_120_knots(rx90, thermal, seed):
    counts = [8, 15, 30, 60, 120]
    for _, robot, path, p in _generated(rx90, thermal, 8, seed):
        _check_chain(robot, path, thermal, p, counts, spline_refinements(robot, path, thermal, p, counts))


def test_a_limit_bound_optimum_is_refined_by_default(motions, thermal):
    # 03: through 2 via points, the thermal budget far from binding: time-optimal tracking of the
    # limits, whose switches 30 knots cannot follow (benchmarks: 0.5–1.6 % above 120 knots on via)
    label, robot, path, p = motions[3]
    fixed = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0))
    res = spline_optimum(robot, path, thermal, p)
    assert refine.limit_bound(fixed, thermal) and fixed.info["knot_chain"] == [30]
    assert res.info["knot_chain"] == [30, 120], label
    assert res.status is SolveStatus.OPTIMAL and res.stretch == 1.0
    assert res.duration < fixed.duration * (1 - 1e-3)  # measured −0.44 %
    # the step of spline_refinements from the same optimum; its counts are both solves'
    chain = spline_refinements(robot, path, thermal, p, [30, 120])
    assert res.duration == chain[-1].duration
    assert res.iterations == chain[0].iterations + chain[1].iterations
    assert res.initial_duration == fixed.initial_duration
    # a step through 60 knots ends at the same vertex (to the SQP's tolerance)
    assert res.duration == pytest.approx(
        spline_refinements(robot, path, thermal, p, [30, 60, 120])[-1].duration, rel=1e-9
    )
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-6
    # no thermal model at all: limit-bound by definition
    assert spline_optimum(robot, path, None).info["knot_chain"] == [30, 120]


def test_a_thermally_bound_optimum_is_refined_too_and_never_longer(motions, thermal):
    # review 18p: only limit-bound optima used to be refined, so the default t_f rose from 15 to 30
    # knots where a budget was barely met (the 15-knot optimum inside it, the 30-knot one on it)
    label, robot, path, p = motions[0]
    fixed = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0))
    res = spline_optimum(robot, path, thermal, p)
    assert not refine.limit_bound(fixed, thermal), label
    assert res.status is SolveStatus.OPTIMAL and res.info["knot_chain"] == [30, 120]
    assert res.duration < fixed.duration  # measured −9.2e-7 relative
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-6
    fifteen = spline_optimum(robot, path, thermal, p, SplineOptions(knots=15))
    assert res.duration <= fifteen.duration * (1 + 1e-9)


def test_a_nested_step_that_stalls_gives_way_to_the_direct_solve(thermal):
    # review 19p, F2: an 11 kg J2 lift cooling at 10 × its budget, 8 knots with zero end
    # accelerations; the nested step to 120 knots stopped in its line search (solver_stopped), and
    # the 8-knot law was kept, 0.29 % longer than the 120-knot optimum
    from thermopt_core.path import LinearPath
    from thermopt_core.robot import default_rx90
    from thermopt_core.robot.parameters import Payload

    a = np.array([0.0, -0.8, -1.4, 0.0, -0.9, 0.0])
    robot = default_rx90(Payload.point_mass(11.0))
    path = LinearPath(a, a + [0, 0.7, -0.5, 0, 0.4, 0])
    p = -10.0 * thermal.budget_rate * spline_optimum(robot, path, None).duration
    opt = SplineOptions(knots=8, zero_end_acceleration=True)
    res = spline_optimum(robot, path, thermal, p, opt)
    coarse = spline_optimum(
        robot, path, thermal, p, SplineOptions(knots=8, zero_end_acceleration=True, limit_bound_knots=0)
    )
    assert res.status is SolveStatus.OPTIMAL and res.info["knot_chain"] == [8, 120]
    assert res.duration < coarse.duration * (1 - 1e-3)  # measured −0.29 %
    assert res.profile.time_law.knots.size == 120
    direct = spline_optimum(robot, path, thermal, p, SplineOptions(knots=120, zero_end_acceleration=True))
    assert res.duration == pytest.approx(direct.duration, rel=1e-9)
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9
    assert res.iterations > coarse.iterations + direct.iterations  # all three solves counted
    assert res.info["nested_step"]["status"] != "optimal"  # what the nested step that stalled ended at


def test_the_refinement_target_is_checked():
    with pytest.raises(InvalidInput, match="limit_bound_knots"):
        SplineOptions(limit_bound_knots=2)
    with pytest.raises(InvalidInput, match="limit_bound_knots"):
        SplineOptions(limit_bound_knots=True)
    assert SplineOptions(knots=200).limit_bound_knots == 120  # ≤ knots: nothing to refine


def test_a_heat_quadrature_short_of_the_exact_heat_is_refined_not_stretched(rx90, thermal):
    """A slow, thermally bound motion through 7 via points (20 s): 8 Gauss nodes per piece put the
    heat 8e-10 of budget·t_f below the exact one, and the dense re-check stretched the optimum
    (status ``repaired``, session 14's probe of 2-12 via points). The solve at 16 nodes per piece
    from that stretched law is the answer: ``optimal``, unstretched, no longer, and inside every
    limit by the independent verifier."""
    m = random_motions(rx90, 16, seed=777, via_fraction=1.0, max_via=12)[0]
    robot = m.robot(rx90)
    path, p = m.path, thermal_resource(robot, m, thermal)
    assert m.n_via == 7
    # (at 30 knots, fixed: at the defaults the chain from 8 knots is optimal there, session 18)
    coarse = spline_optimum(robot, path, thermal, p, SplineOptions(gauss_points=8, limit_bound_knots=0))
    assert coarse.status is SolveStatus.REPAIRED and refine.quadrature_short(coarse)
    assert coarse.info["gauss_chain"] == [8]  # a node count the caller chose is kept
    res = spline_optimum(robot, path, thermal, p, SplineOptions(limit_bound_knots=0))  # 30 knots
    assert res.status is SolveStatus.OPTIMAL and res.stretch == 1.0
    assert res.info["gauss_chain"] == [8, 16] and res.info["gauss_points"] == 16
    # at the defaults the 120-knot step from there, kept only if optimal and no longer
    default = spline_optimum(robot, path, thermal, p)
    assert default.status is SolveStatus.OPTIMAL and default.duration <= res.duration
    assert "gauss_chain" in default.info
    assert res.duration <= coarse.duration
    assert res.iterations > coarse.iterations  # both solves counted
    assert worst(verify(robot, path, thermal, res.profile.time_law, p)) <= 1e-9
