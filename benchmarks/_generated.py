"""Issue 15: the spline optimum against toppra-derated and COPP on seeded generated motions.

Motions from :func:`thermopt_core.path.generate.random_motions` (configurations uniform in the
joint ranges, straight and 2–4 via-point paths, 0 / 3 / 6 kg, the thermal constraint active on
half), none of them a built-in task's. Every profile — ours and the peers' — is checked by the
independent verifier of tests/core/profiles/independent.py (per-sample Pinocchio RNEA, friction
re-implemented, Gauss quadrature on ≤ 1 ms sub-intervals split at every knot, breakpoint and
joint reversal, limits at 1 ms, every node and both sides of every split point).
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from _peers import STATIONS, copp_weighted, toppra_derated
from _timing import Timing, measure, reference_workload, summary

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' independent verifier
from tests.core.profiles.independent import verify, worst  # noqa: E402

WARM_REPEAT = 5
RATIO_MIN = 0.999  # the issue's check: peer / ours at least this on every motion
WORST_MAX = 1e-6  # a profile passes the independent verifier with its worst violation at most this


@dataclass
class GenRow:
    label: str
    via: int
    thermal: str
    ours: float
    status: str
    stretch: float
    ours_worst: float
    fallbacks: int
    timing: Timing
    toppra: float | None
    toppra_worst: float | None
    toppra_s: float
    copp: float | None
    copp_worst: float | None
    copp_s: float
    knots: int  # of the law returned: 30, or the end of the limit-bound refinement chain


def measure_generated(m, base, thermal, viscous_constraint, work) -> GenRow:
    robot, path = m.robot(base), m.path
    p = thermal_resource(robot, m, thermal)
    opt = SplineOptions(knots=30)  # the defaults: the optimum refined to 120 knots (kept where faster)

    def solve():
        return spline_optimum(robot, path, thermal, p, opt)

    timing, res = measure(solve, solve, work, WARM_REPEAT)
    ours_v = worst(verify(robot, path, thermal, res.profile.time_law, p))
    top = toppra_derated(robot, path, thermal, p, viscous_constraint)
    cop = copp_weighted(robot, path, thermal, p)

    def peer(x):
        if x.law is None:
            return None, None
        return x.law.duration, worst(verify(robot, path, thermal, x.law, p))

    t_top, w_top = peer(top)
    t_cop, w_cop = peer(cop)
    return GenRow(
        m.label,
        m.n_via,
        m.thermal,
        res.duration,
        res.status.value,
        res.stretch,
        ours_v,
        res.info["slsqp_fallbacks"],
        timing,
        t_top,
        w_top,
        top.seconds,
        t_cop,
        w_cop,
        cop.seconds,
        res.info["knot_chain"][-1],
    )


def _f(x, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def print_generated(rows: list[GenRow]) -> None:
    print("\n### Generated motions: ours vs toppra-derated and COPP (issue 15)\n")
    print(
        "| motion | via | thermal | ours t_f (s) | status (knots) | stretch − 1 | ours worst "
        "| cold / warm (ms; ×reference) "
        "| toppra-derated t_f (s) | worst | **toppra / ours** | COPP t_f (s) | worst | **COPP / ours** |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rt = r.toppra / r.ours if r.toppra else None
        rc = r.copp / r.ours if r.copp else None
        print(
            f"| {r.label} | {r.via} | {r.thermal} | {r.ours:.4f} | {r.status} ({r.knots}) "
            f"| {r.stretch - 1:.1e} "
            f"| {r.ours_worst:+.1e} | {r.timing.cold * 1e3:.1f} / {r.timing.warm * 1e3:.1f} "
            f"(×{r.timing.cold_ratio:.2f} / ×{r.timing.warm_ratio:.2f}) | {_f(r.toppra, '.4f')} "
            f"| {_f(r.toppra_worst, '+.1e')} | **{_f(rt, '.4f')}** | {_f(r.copp, '.4f')} "
            f"| {_f(r.copp_worst, '+.1e')} | **{_f(rc, '.4f')}** |"
        )
    for name, sel in (
        ("all", rows),
        ("straight", [r for r in rows if not r.via]),
        ("via", [r for r in rows if r.via]),
    ):
        rt = [r.toppra / r.ours for r in sel if r.toppra]
        rc = [r.copp / r.ours for r in sel if r.copp]
        print(
            f"\n{name} ({len(sel)} motions): toppra-derated / ours median {_med(rt)}, min {_min(rt)} "
            f"({len(rt)} solved); COPP / ours median {_med(rc)}, min {_min(rc)} ({len(rc)} solved)"
        )
    worst_ours = max(r.ours_worst for r in rows)
    n_fb = sum(r.fallbacks for r in rows)
    print(
        f"\nours: worst independent violation {worst_ours:+.2e} (target ≤ 1e-6: "
        f"{'met' if worst_ours <= 1e-6 else 'NOT met'}); statuses {sorted({r.status for r in rows})}; "
        f"repaired {sum(r.status == 'repaired' for r in rows)}; SLSQP fallbacks at 30 knots "
        f"{n_fb} (target 0: {'met' if not n_fb else 'NOT met'})."
        f" Peers' wall time per motion (all bisection steps, {STATIONS} stations): toppra median "
        f"{_ms(rows, 'toppra_s', '.2f')} s, COPP median {_ms(rows, 'copp_s', '.2f')} s."
    )
    print(summary("solve times, defaults (30 knots, refined to 120 where faster)", [r.timing for r in rows]))
    for peer in ("toppra", "copp"):
        print(ratio_check(rows, peer))


def ratio_check(rows: list[GenRow], peer: str) -> str:
    """The issue's check ``peer / ours ≥ 0.999`` on every motion, over all motions and over those
    whose peer profile passes the independent verifier (worst ≤ 1e-6)."""
    name = {"toppra": "toppra-derated", "copp": "COPP"}[peer]
    solved = [r for r in rows if getattr(r, peer) is not None]
    below = [r for r in solved if getattr(r, peer) / r.ours < RATIO_MIN]
    verified = [r for r in solved if getattr(r, f"{peer}_worst") <= WORST_MAX]
    below_v = [r for r in verified if getattr(r, peer) / r.ours < RATIO_MIN]
    ok_all = not below and len(solved) == len(rows)
    detail = ", ".join(
        f"{r.label} {getattr(r, peer) / r.ours:.4f} (its worst {getattr(r, f'{peer}_worst'):+.1e})"
        for r in below
    )
    return (
        f"check {name} / ours ≥ {RATIO_MIN} on every motion: {'met' if ok_all else 'NOT met'}"
        f" on all {len(rows)} ({len(solved)} solved, {len(below)} below{': ' + detail if detail else ''}); "
        f"{'met' if not below_v else 'NOT met'} on the {len(verified)} whose {name} profile passes the "
        f"verifier (worst ≤ {WORST_MAX:g}, {len(below_v)} below)"
    )


def _ms(rows, key: str, fmt: str = ".1f") -> str:
    return format(statistics.median(getattr(r, key) for r in rows), fmt)


def _med(x):
    return f"{statistics.median(x):.4f}" if x else "—"


def _min(x):
    return f"{min(x):.4f}" if x else "—"


def run_generated(
    base, thermal, viscous_constraint, count: int, seed: int, via_fraction: float = 0.4, max_via: int = 4
) -> list[GenRow]:
    rows = []
    work = reference_workload(base)
    for m in random_motions(base, count, seed=seed, via_fraction=via_fraction, max_via=max_via):
        rows.append(measure_generated(m, base, thermal, viscous_constraint, work))
        r = rows[-1]
        print(
            f"{r.label}: ours {r.ours:.4f} {r.status} ({r.timing.warm * 1e3:.1f} ms), "
            f"toppra {_f(r.toppra, '.4f')}, "
            f"COPP {_f(r.copp, '.4f')}",
            flush=True,
        )
    print_generated(rows)
    return rows


def time_ours(
    base,
    thermal,
    count: int,
    seed: int,
    repeat: int = 7,
    refine: bool = False,
    via_fraction: float = 0.4,
    max_via: int = 4,
) -> list[Timing]:
    """Solve times only (no peers, no verifier) at 30 knots on the generated motions (``refine``:
    at the defaults, the optimum refined to 120 knots): cold (the
    first call for fresh robot and path objects: knots, path coefficients, index arrays not yet
    cached) and warm (median of ``repeat`` further calls), each also as a ratio to the reference
    computation of :mod:`_timing` timed around it."""
    work = reference_workload(base)
    opt = SplineOptions(knots=30, limit_bound_knots=120 if refine else 0)
    rows: list[tuple[int, Timing]] = []
    fallbacks = 0
    for m in random_motions(base, count, seed=seed, via_fraction=via_fraction, max_via=max_via):
        robot, path = m.robot(base), m.path
        p = thermal_resource(robot, m, thermal)

        def solve(robot=robot, path=path, p=p):
            return spline_optimum(robot, path, thermal, p, opt)

        timing, res = measure(solve, solve, work, repeat)
        fallbacks += res.info["slsqp_fallbacks"]
        rows.append((m.n_via, timing))
        print(
            f"{m.label}: cold {timing.cold * 1e3:.1f} ms (×{timing.cold_ratio:.3f}), "
            f"warm {timing.warm * 1e3:.1f} ms "
            f"(×{timing.warm_ratio:.3f}), reference {timing.reference * 1e3:.2f} ms, {res.status.value}, "
            f"{res.iterations} iterations, fallbacks {res.info['slsqp_fallbacks']}",
            flush=True,
        )
    for name, sel in (
        ("all", rows),
        ("straight", [r for r in rows if not r[0]]),
        ("via", [r for r in rows if r[0]]),
    ):
        print(summary(name, [t for _, t in sel]))
    print(f"SLSQP fallbacks at 30 knots: {fallbacks}")
    return [t for _, t in rows]
