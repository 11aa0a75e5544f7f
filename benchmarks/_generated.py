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
import time
from dataclasses import dataclass
from pathlib import Path

from _peers import STATIONS, copp_weighted, toppra_derated

from thermopt_core.path.generate import random_motions, thermal_resource
from thermopt_core.profiles import SplineOptions, spline_optimum

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' independent verifier
from tests.core.profiles.independent import verify, worst  # noqa: E402

WARM_REPEAT = 5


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
    cold_ms: float
    warm_ms: float
    toppra: float | None
    toppra_worst: float | None
    toppra_s: float
    copp: float | None
    copp_worst: float | None
    copp_s: float


def measure_generated(m, base, thermal, viscous_constraint) -> GenRow:
    robot, path = m.robot(base), m.path
    p = thermal_resource(robot, m, thermal)
    opt = SplineOptions(knots=30)
    t0 = time.perf_counter()
    res = spline_optimum(robot, path, thermal, p, opt)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(WARM_REPEAT):
        t0 = time.perf_counter()
        spline_optimum(robot, path, thermal, p, opt)
        warm.append(time.perf_counter() - t0)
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
        cold * 1e3,
        statistics.median(warm) * 1e3,
        t_top,
        w_top,
        top.seconds,
        t_cop,
        w_cop,
        cop.seconds,
    )


def _f(x, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def print_generated(rows: list[GenRow]) -> None:
    print("\n### Generated motions: ours vs toppra-derated and COPP (issue 15)\n")
    print(
        "| motion | via | thermal | ours t_f (s) | status | stretch − 1 | ours worst | cold / warm (ms) "
        "| toppra-derated t_f (s) | worst | **toppra / ours** | COPP t_f (s) | worst | **COPP / ours** |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rt = r.toppra / r.ours if r.toppra else None
        rc = r.copp / r.ours if r.copp else None
        print(
            f"| {r.label} | {r.via} | {r.thermal} | {r.ours:.4f} | {r.status} | {r.stretch - 1:.1e} "
            f"| {r.ours_worst:+.1e} | {r.cold_ms:.1f} / {r.warm_ms:.1f} | {_f(r.toppra, '.4f')} "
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
    print(
        f"\nours: worst independent violation {max(r.ours_worst for r in rows):+.2e}; "
        f"statuses {sorted({r.status for r in rows})}; repaired {sum(r.status == 'repaired' for r in rows)}; "
        f"SLSQP fallbacks {sum(r.fallbacks for r in rows)}; median solve cold {_ms(rows, 'cold_ms')} ms, "
        f"warm {_ms(rows, 'warm_ms')} ms (30 knots). Peers' wall time per motion (all bisection steps, "
        f"{STATIONS} stations): toppra median {_ms(rows, 'toppra_s', '.2f')} s, "
        f"COPP median {_ms(rows, 'copp_s', '.2f')} s."
    )


def _ms(rows, key: str, fmt: str = ".1f") -> str:
    return format(statistics.median(getattr(r, key) for r in rows), fmt)


def _med(x):
    return f"{statistics.median(x):.4f}" if x else "—"


def _min(x):
    return f"{min(x):.4f}" if x else "—"


def run_generated(base, thermal, viscous_constraint, count: int, seed: int) -> list[GenRow]:
    rows = []
    for m in random_motions(base, count, seed=seed):
        rows.append(measure_generated(m, base, thermal, viscous_constraint))
        r = rows[-1]
        print(
            f"{r.label}: ours {r.ours:.4f} {r.status} ({r.warm_ms:.1f} ms), toppra {_f(r.toppra, '.4f')}, "
            f"COPP {_f(r.copp, '.4f')}",
            flush=True,
        )
    print_generated(rows)
    return rows


def time_ours(base, thermal, count: int, seed: int, repeat: int = 7) -> None:
    """Solve times only (no peers, no verifier): cold (set-up not cached) and warm (median of
    ``repeat``) at 30 knots, wall and CPU time, on the same generated motions."""
    rows = []
    for m in random_motions(base, count, seed=seed):
        robot, path = m.robot(base), m.path
        p = thermal_resource(robot, m, thermal)
        t0, c0 = time.perf_counter(), time.process_time()
        res = spline_optimum(robot, path, thermal, p)
        cold, cold_cpu = time.perf_counter() - t0, time.process_time() - c0
        warm, warm_cpu = [], []
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            spline_optimum(robot, path, thermal, p)
            warm.append(time.perf_counter() - t0)
            warm_cpu.append(time.process_time() - c0)
        w, wc = statistics.median(warm), statistics.median(warm_cpu)
        rows.append((m.n_via, cold, cold_cpu, w, wc, res))
        print(
            f"{m.label}: cold {cold * 1e3:.1f} ms (CPU {cold_cpu * 1e3:.1f}), warm {w * 1e3:.1f} ms "
            f"(CPU {wc * 1e3:.1f}), {res.status.value}, fallbacks {res.info['slsqp_fallbacks']}",
            flush=True,
        )
    for name, sel in (
        ("all", rows),
        ("straight", [r for r in rows if not r[0]]),
        ("via", [r for r in rows if r[0]]),
    ):
        med = [statistics.median(r[i] for r in sel) * 1e3 for i in (1, 2, 3, 4)]
        print(
            f"{name} ({len(sel)}): median cold {med[0]:.1f} ms (CPU {med[1]:.1f}), warm {med[2]:.1f} ms "
            f"(CPU {med[3]:.1f})"
        )
