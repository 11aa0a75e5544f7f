"""Unseen generated tasks: uniform derating vs bzb vs two-level, every answer re-run (issue 14).

    .venv/bin/python benchmarks/unseen_tasks.py [-j 2] [--tasks 20] [--seeds 3] [--max-cycles 300]
    .venv/bin/python benchmarks/unseen_tasks.py --tasks 2 --seeds 1 --max-cycles 60   # quick check
    .venv/bin/python benchmarks/unseen_tasks.py --render-only                         # from out/
    .venv/bin/python benchmarks/unseen_tasks.py --task-seeds 1 4 5 --methods two-level --point-estimate \
        --seeds 1 --max-cycles 60 --no-write             # the confidence's cost on chosen tasks

Tasks come from :func:`thermopt_core.cell.generate.generate_case` (task seeds 0..N−1; each case
carries its own T_max and states whether the thermal constraint or the torques bind at the uniform
optimum). Each task runs with cell seeds 0..K−1 and each method: ``uniform`` (:class:`UniformDerating`,
its own budget, ``--uniform-cycles``), ``bzb`` and ``two-level`` (:class:`CellOptimisation`, default
:class:`OptimisationConfig` but ``max_cycles``). Every answer (``result.command``) is then
**re-run on a fresh SimulatedCell** with seed 10 000 + cell seed for ``--rerun-cycles`` cycles and
measured independently of the optimiser: the cell's torque events, the commanded joint velocities
against their limits (the controller's profiles, which the cell executes), the cycle time (mean ±
sd, min, max over the re-run) and the simulator's truth channel: the plant's stabilised temperature
at the answer's expected cycle (every PLC wait at its mean: what hours of production converge to,
the figure the targets judge), and beside it the re-run cycles' stabilised temperatures weighted by
their durations (``true_excess_rerun_k``; 50 cycles of random waits scatter it by a few 0.1 K).

**Cycles to convergence**: the first cycle after which the best feasible cycle time the optimiser
reports stays within 0.1 % of its final best, counting every executed cycle from the nominal cycle 0
(as in ``paper_tables.py``). **Events after the first per motion**: executed cycles of the
optimisation with a torque/velocity event on a motion that already had one earlier in the run.

**Cost** (measured on the quick run, 2 cores shared with other work, load ~10): a 60-cycle run
took 81–228 s (bzb) and 176–371 s (two-level) on 8–11 motions, uniform 3–7 s; the full default
run (20 × 3 × 3, 200 cycles) is hours of CPU: use ``-j`` and, to trim, ``--max-motions``.

Records go to ``benchmarks/out/unseen_tasks/<task>_<method>_s<seed>.json``, the tables to
``benchmarks/out/unseen_tasks.md`` and, for a full run (≥ 20 tasks × ≥ 3 seeds, or ``--write``), to
the section of ``BENCHMARKS.md`` named below (replaced, other sections kept).
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import json
import math
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from _common import machine, replace_section  # noqa: E402
from _paper_runs import RecordingCell, convergence_index, write_record  # noqa: E402

from thermopt_core.cell import CycleCommand, SimulatedCell  # noqa: E402
from thermopt_core.cell.generate import GeneratedCase, generate_case  # noqa: E402
from thermopt_core.optimize.expected import ExpectedWaits, deterministic_time_s  # noqa: E402
from thermopt_core.optimize.pipeline import make_optimisation, make_problem  # noqa: E402
from thermopt_core.optimize.results import OptimisationConfig, has_answer  # noqa: E402
from thermopt_core.robot import default_rx90  # noqa: E402
from thermopt_core.thermal.defaults import default_thermal_model  # noqa: E402

OUT = HERE / "out"
SECTION = "## Unseen generated tasks: uniform vs bzb vs two-level, answers re-run (issue 14)"
METHODS = ("uniform", "bzb", "two-level")
RERUN_SEED_OFFSET = 10_000
TARGETS = {
    "answers_with_event": "0 answers with a torque or velocity event (re-run)",
    "repeat_events": "0 executed cycles with an event after the first one per motion",
    "within_t_max": "true stabilised T ≤ T_max in ≥ 95 % of runs",
    "within_half_k": "true stabilised T ≤ T_max + 0.5 K in all runs",
    "not_slower": "bzb and two-level expected cycle ≤ uniform's on every task",
    "thermal_gain": "two-level ≥ 5 % better than uniform on thermally bound tasks",
    "median_convergence": "median cycles to convergence ≤ 50",
    "confidence_cost": "cost of the 95 % confidence vs the point estimate stated per task (goal ≤ 2 %)",
}


@functools.lru_cache(maxsize=64)
def _case(task_seed: int, max_motions: int = 12, hot_nominal: bool = False) -> GeneratedCase:
    if hot_nominal:  # thermally bound below the task's own cycle (GeneratorOptions.hot_nominal)
        return generate_case(task_seed, max_motions=max_motions, bound="thermal", hot_nominal=True)
    return generate_case(task_seed, max_motions=max_motions)


def _repeat_events(events: list[tuple[str, ...]]) -> int:
    """Cycles with an event on a motion (the label before ':') that already had one earlier."""
    seen: set[str] = set()
    repeats = 0
    for cycle_events in events:
        labels = {e.split(":", 1)[0] for e in cycle_events}
        if labels & seen:
            repeats += 1
        seen |= labels
    return repeats


def _rerun(case: GeneratedCase, problem, command: CycleCommand, seed: int, cycles: int) -> dict[str, Any]:
    """The answer on a fresh cell: events, velocities, cycle times, true stabilised temperatures."""
    thermal = problem.thermal
    cell = SimulatedCell(case.task, thermal_model=thermal, seed=seed)
    times, expected, stab, event_cycles = [], [], [], 0
    waits = ExpectedWaits(case.task)
    for _ in range(cycles):
        m = cell.execute(command)
        times.append(m.cycle_time_s)
        expected.append(deterministic_time_s(m) + waits.total_s)
        stab.append(m.truth.stabilised_c)
        event_cycles += bool(m.events)
    robot = default_rx90()
    velocity = max(
        float(np.max(np.abs(p.sample_grid(0.004).qd) / robot.velocity_limit))
        for p in problem.command_profiles(command)
    )
    # The plant integrates the heat over hours: its long-run temperature is the time-weighted mean
    # of the cycles' stabilised ones (eq. 1 is linear in the mean-square terms, each cycle's weighted
    # by its duration), not their plain mean, which reads high when waits vary (Jensen). Over 50
    # cycles that mean still scatters with the waits drawn (generated_1101: +0.42 K on one 50-cycle
    # sample, −0.34 … −0.16 K over 400): the excess is judged at the expected cycle, the plant's
    # stabilised temperature with every wait at its mean (the simulator's truth channel).
    weights = np.asarray(times) / np.sum(times)
    mean_stab = weights @ np.asarray(stab)
    t_max = thermal.t_max_c
    expected_stab = np.asarray(cell.expected_truth(command).stabilised_c)
    return {
        "cycles": cycles,
        "event_cycles": event_cycles,
        "velocity_fraction": velocity,
        "mean_s": float(np.mean(times)),
        "sd_s": float(np.std(times, ddof=1)) if cycles > 1 else 0.0,
        "min_s": float(np.min(times)),
        "max_s": float(np.max(times)),
        "expected_s": float(np.mean(expected)),
        "true_stab_mean_c": mean_stab.tolist(),
        "true_stab_expected_c": expected_stab.tolist(),
        "true_excess_k": float(np.max(expected_stab - t_max)),
        "true_excess_rerun_k": float(np.max(mean_stab - t_max)),
        "true_excess_worst_cycle_k": float(np.max(np.asarray(stab) - t_max)),
    }


def execute_run(spec: dict[str, Any], out_dir: str | None = None) -> dict[str, Any]:
    """One (task, cell seed, method) run to its stop, then its answer re-run on a fresh cell."""
    wall0 = time.perf_counter()
    case = _case(spec["task_seed"], spec.get("max_motions", 12), spec.get("hot_nominal", False))
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    robot = default_rx90()
    method = spec["method"]
    config = dict(spec["config"])
    confidence = float(config.pop("confidence", 0.95))
    problem = make_problem(method, case.task, robot, thermal, confidence=confidence)
    cell = RecordingCell(SimulatedCell(case.task, thermal_model=thermal, seed=spec["seed"]))
    budget = spec["uniform_cycles"] if method == "uniform" else spec["max_cycles"]
    opt: Any = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=budget, **config))
    best: list[float | None] = []
    while (report := opt.step()) is not None:
        best.append(report.best_cycle_time_s)
    result = opt.result()
    optimise_s = time.perf_counter() - wall0
    k = convergence_index(best)
    answered = has_answer(result.to_dict())  # its own point or the uniform answer standing
    rerun = _rerun(case, problem, result.command, RERUN_SEED_OFFSET + spec["seed"], spec["rerun_cycles"])
    record = {
        "spec": spec,
        "task": case.task.name,
        "motions": len(case.task.motions),
        "bound": case.bound,
        "t_max_c": case.t_max_c,
        "nominal_expected_s": case.nominal.cycle_time_s,
        "answered": answered,
        "result": result.to_dict(),
        "cycles": result.cycles,
        "conv_cycles": None if k is None else k + 1,
        "violations": result.violations,
        "event_cycles": int(sum(bool(e) for e in cell.events)),
        "repeat_event_cycles": _repeat_events(cell.events),
        "rerun": rerun,
        "optimise_wall_s": optimise_s,
        "commit": _commit(),  # the library the run used (a render may come later, elsewhere)
        "wall_s": time.perf_counter() - wall0,
    }
    if out_dir is not None:
        write_record(out_dir, spec["name"], record)
    return record


def task_seeds(args: argparse.Namespace) -> list[int]:
    """The generated tasks' seeds: ``--task-seeds`` if given, else ``--tasks`` from ``--first-task``."""
    if args.task_seeds:
        return list(args.task_seeds)
    return list(range(args.first_task, args.first_task + args.tasks))


def plan(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every run of the benchmark, the expensive ones first (two-level, then bzb, then uniform)."""
    specs = []
    extra: dict[str, Any] = {}
    confidence = True  # the problems take a confidence (bzb@0 / two-level@0: the point estimate)
    for method in ("two-level", "bzb", "uniform"):
        if method not in args.methods:
            continue
        for t in task_seeds(args):
            for s in range(args.seeds):
                variants = [] if args.point_estimate_only else [("", extra)]
                if method != "uniform" and confidence and (args.point_estimate or args.point_estimate_only):
                    variants.append(("@0", {"confidence": 0.0}))
                for tag, cfg in variants:
                    specs.append(
                        {
                            "name": f"{'hot' if args.hot_nominal else 't'}{t:02d}_{method}"
                            f"{tag.replace('@', '_c')}_s{s}",
                            "task_seed": t,
                            "seed": s,
                            "method": method + tag,
                            "config": cfg,
                            "max_cycles": args.max_cycles,
                            "uniform_cycles": args.uniform_cycles,
                            "rerun_cycles": args.rerun_cycles,
                            "max_motions": args.max_motions,
                            "hot_nominal": args.hot_nominal,
                        }
                    )
    for spec in specs:  # "bzb@0" runs the bzb problem with the config's point estimate
        spec["method"], spec["variant"] = spec["method"].split("@")[0], spec["method"]
    return specs


# ----- the tables ----------------------------------------------------------------------------
def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    return statistics.median(xs) if xs else None


def _answered(record: dict[str, Any]) -> bool:
    """The run gave settings to load: its own point, or the uniform answer it fell back to (the
    pipeline's answer then, and what the re-run ran)."""
    res = record["result"]
    fallback = res.get("answer_source") == "uniform" and math.isfinite(
        res.get("optimized_cycle_time_s", math.nan)
    )
    return bool(record["answered"]) or fallback


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task × method figures over the seeds, and the targets."""
    by: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for r in records:
        by.setdefault((r["spec"]["task_seed"], r["spec"].get("variant", r["spec"]["method"])), []).append(r)
    tasks = sorted({k[0] for k in by})
    rows = []
    for t in tasks:
        info = next(r for (tt, _), rs in by.items() if tt == t for r in rs)
        row: dict[str, Any] = {
            "task_seed": t,
            "task": info["task"],
            "motions": info["motions"],
            "bound": info["bound"],
            "t_max_c": info["t_max_c"],
            "nominal_s": info["nominal_expected_s"],
        }
        uni = {r["spec"]["seed"]: r for r in by.get((t, "uniform"), [])}
        for variant in sorted({k[1] for k in by if k[0] == t}):
            rs = sorted(by[(t, variant)], key=lambda r: r["spec"]["seed"])
            means = [r["rerun"]["mean_s"] if _answered(r) else math.nan for r in rs]
            expected = [_expected(r) if _answered(r) else math.nan for r in rs]
            # The issue's gain: 1 − expected / expected, each setting's cycle with its PLC waits at
            # their expected value (the re-run's mean keeps the draws' scatter, ±0.4 % over 50 cycles)
            gains = [
                1 - _expected(r) / _expected(uni[r["spec"]["seed"]])
                for r in rs
                if _answered(r) and r["spec"]["seed"] in uni and _answered(uni[r["spec"]["seed"]])
            ]
            row[variant] = {
                "runs": len(rs),
                "answered": sum(_answered(r) for r in rs),
                "mean_s": float(np.nanmean(means)) if any(not math.isnan(m) for m in means) else math.nan,
                "expected_s": float(np.nanmean(expected))
                if any(not math.isnan(m) for m in expected)
                else math.nan,
                "sd_s": float(np.mean([r["rerun"]["sd_s"] for r in rs])),
                "min_s": min(r["rerun"]["min_s"] for r in rs),
                "max_s": max(r["rerun"]["max_s"] for r in rs),
                "gain_nominal": float(np.nanmean([1 - m / row["nominal_s"] for m in expected]))
                if any(not math.isnan(m) for m in expected)
                else math.nan,
                "gain_uniform": float(np.mean(gains)) if gains else None,
                "min_gain_uniform": min(gains) if gains else None,
                "worst_excess_k": max(r["rerun"]["true_excess_k"] for r in rs),
                "rerun_event_runs": sum(
                    r["rerun"]["event_cycles"] > 0 or r["rerun"]["velocity_fraction"] > 1 + 1e-9 for r in rs
                ),
                "repeat_events": sum(r["repeat_event_cycles"] for r in rs),
                # runs whose answer is the method's own point (not the uniform fallback)
                "own": sum(r["result"].get("answer_source") == r["spec"]["method"] for r in rs),
                "violations": sum(r["violations"] for r in rs),
                "conv_median": _median([r["conv_cycles"] for r in rs]),
                "cycles_median": _median([r["cycles"] for r in rs]),
            }
        rows.append(row)
    return {"rows": rows, "targets": _targets(records, rows), "confidence_costs": confidence_costs(records)}


def _targets(records: list[dict[str, Any]], rows: list[dict[str, Any]]) -> list[tuple[str, str, bool | None]]:
    """(target, measured, met) for every check of the issue the runs can answer."""
    main = [r for r in records if r["spec"].get("variant", r["spec"]["method"]) in METHODS]
    out: list[tuple[str, str, bool | None]] = []
    answered = [r for r in main if _answered(r)]
    bad = [r for r in answered if r["rerun"]["event_cycles"] or r["rerun"]["velocity_fraction"] > 1 + 1e-9]
    out.append((TARGETS["answers_with_event"], f"{len(bad)} of {len(answered)} answers", not bad))
    rep = sum(r["repeat_event_cycles"] for r in main)
    out.append((TARGETS["repeat_events"], f"{rep} cycles over {len(main)} runs", rep == 0))
    ex = [r["rerun"]["true_excess_k"] for r in answered]
    within = sum(e <= 0 for e in ex)
    share = within / len(ex) if ex else math.nan
    out.append((TARGETS["within_t_max"], f"{within} of {len(ex)} ({100 * share:.0f} %)", share >= 0.95))
    worst = max(ex) if ex else math.nan
    out.append((TARGETS["within_half_k"], f"worst {worst:+.2f} K", bool(ex) and worst <= 0.5))
    slower = []
    for row in rows:
        u = row.get("uniform", {}).get("expected_s", math.nan)
        for m in ("bzb", "two-level"):
            v = row.get(m, {}).get("expected_s", math.nan)
            if not (math.isnan(u) or math.isnan(v)) and v > u:
                slower.append(f"{row['task']} {m} {100 * (v / u - 1):+.1f} %")
    compared = sum(1 for row in rows for m in ("bzb", "two-level") if m in row and "uniform" in row)
    out.append(
        (
            TARGETS["not_slower"],
            f"{len(slower)} of {compared} task×method slower" + (f" ({'; '.join(slower)})" if slower else ""),
            not slower,
        )
    )
    thermal = [row for row in rows if row["bound"] == "thermal" and "two-level" in row and "uniform" in row]

    def gain(row: dict[str, Any]) -> float:
        g = row["two-level"]["gain_uniform"]  # (0.0 when the uniform answer stood: not "missing")
        return math.nan if g is None else float(g)

    short = [
        f"{row['task']} {100 * gain(row):+.1f} %"
        + (
            f" ({row['two-level']['own']}/{row['two-level']['runs']} own)"
            if row["two-level"]["own"] < row["two-level"]["runs"]
            else ""
        )
        for row in thermal
        if not gain(row) >= 0.05
    ]
    out.append(
        (
            TARGETS["thermal_gain"],
            f"{len(thermal) - len(short)} of {len(thermal)} tasks"
            + (f" (short: {'; '.join(short)})" if short else ""),
            bool(thermal) and not short,
        )
    )
    for m in ("bzb", "two-level"):
        conv = _median([r["conv_cycles"] for r in main if r["spec"]["method"] == m])
        out.append(
            (f"{TARGETS['median_convergence']} ({m})", _fmt(conv, ".0f"), conv is not None and conv <= 50)
        )
    costs = confidence_costs(records)
    if not costs:
        out.append((TARGETS["confidence_cost"], "not measured (run with --point-estimate)", None))
    else:
        values = [c for *_, c in costs]
        worst = max(costs, key=lambda c: c[-1])
        over = sum(c > 0.02 for c in values)
        out.append(
            (
                TARGETS["confidence_cost"],
                f"median {100 * statistics.median(values):+.1f} %, worst {100 * worst[-1]:+.1f} % "
                f"({worst[0]} {worst[1]}), {over} of {len(values)} task×method above 2 % "
                "(same cell seeds; per task below)",
                over == 0,
            )
        )
    return out


def confidence_costs(records: list[dict[str, Any]]) -> list[tuple[str, str, float]]:
    """(task, method, cost) of the 95 % confidence against the point estimate: the expected cycle
    at the default confidence over the one at confidence 0, on the same cell seeds, minus 1."""
    runs = {
        (r["task"], r["spec"].get("variant", r["spec"]["method"]), r["spec"]["seed"]): r
        for r in records
        if _answered(r)
    }
    out = []
    for task in sorted({k[0] for k in runs}):
        for m in ("bzb", "two-level"):
            pairs = [
                (_expected(runs[(task, m, s)]), _expected(runs[(task, f"{m}@0", s)]))
                for (t, v, s) in runs
                if t == task and v == m and (task, f"{m}@0", s) in runs
            ]
            if pairs:
                out.append((task, m, float(np.mean([a / b - 1 for a, b in pairs]))))
    return out


def _expected(record: dict[str, Any]) -> float:
    """The answer's expected cycle time on its re-run: each cycle's deterministic part (as the
    controller ran it) with every PLC wait at its expected value, averaged."""
    return float(record["rerun"]["expected_s"])


def _seed_list(seeds: list[int]) -> str:
    """``0–19`` for a range, else the seeds one by one."""
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def render(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    rows, targets = summary["rows"], summary["targets"]
    variants = [v for v in METHODS if any(v in r for r in rows)]
    hot = ", bound='thermal', hot_nominal=True" if meta.get("hot_nominal") else ""
    lines = [
        SECTION,
        "",
        f"`{meta['command']}` at library commit {meta['commit']}, {meta['date']}; {meta['machine']}; "
        f"{meta['runs']} runs, {meta['wall_s']:.0f} s wall with {meta['jobs']} worker(s).",
        "",
        f"{len(meta['task_seeds'])} generated tasks (`generate_case(seed{hot})`, seeds "
        f"{_seed_list(meta['task_seeds'])}) × cell seeds 0–{meta['seeds'] - 1} × "
        f"{', '.join(variants)} (2–{meta['max_motions']} motions); "
        f"budgets: uniform {meta['uniform_cycles']} cycles, bzb / two-level {meta['max_cycles']} "
        f"(default `OptimisationConfig` otherwise). Every answer re-run for {meta['rerun_cycles']} cycles "
        "on a fresh cell (seed 10 000 + cell seed).",
        "",
        "### Targets (issue 14, Checks)",
        "",
        "| target | measured | met |",
        "|---|---|---|",
    ]
    for target, measured, met in targets:
        lines.append(f"| {target} | {measured} | {'–' if met is None else ('yes' if met else '**no**')} |")
    lines += [
        "",
        "### Per task (means over the cell seeds; cycle times in s)",
        "",
        "Columns per method: expected t_c (the re-run's cycles with each PLC wait at its expected "
        "value) · the re-run's measured mean t_c ± sd (min–max) · gain over the uniform answer "
        "(expected t_c) · worst "
        "true stabilised T − T_max at the expected cycle (K) · runs whose re-run had an event · "
        "median cycles to convergence "
        "· (bzb, two-level) runs whose answer is the method's own point, not the uniform fallback.",
        "",
        "| task | N | bound | T_max | nominal | " + " | ".join(variants) + " |",
        "|---|---|---|---|---|" + "---|" * len(variants),
    ]
    for row in rows:
        cells = []
        for v in variants:
            f = row.get(v)
            if f is None:
                cells.append("–")
                continue
            gain = (
                ""
                if v == "uniform"
                else f" · {_fmt(None if f['gain_uniform'] is None else 100 * f['gain_uniform'], '+.1f')} %"
            )
            cells.append(
                f"{_fmt(f.get('expected_s', math.nan), '.3f')} · "
                f"{_fmt(f['mean_s'], '.2f')} ± {_fmt(f['sd_s'], '.2f')} ({_fmt(f['min_s'], '.2f')}–"
                f"{_fmt(f['max_s'], '.2f')}){gain} · {f['worst_excess_k']:+.2f} K · "
                f"{f['rerun_event_runs']} ev · {_fmt(f['conv_median'], '.0f')} cyc"
                + ("" if v == "uniform" else f" · {f['own']}/{f['runs']} own")
                + ("" if f["answered"] == f["runs"] else f" · {f['runs'] - f['answered']} no answer")
            )
        lines.append(
            f"| {row['task']} | {row['motions']} | {row['bound']} | {row['t_max_c']:g} | "
            f"{row['nominal_s']:.2f} | " + " | ".join(cells) + " |"
        )
    costs = summary.get("confidence_costs") or []
    if costs:
        lines += [
            "",
            "### Cost of the 95 % confidence against the point estimate (confidence 0), same cell seeds",
            "",
            "Expected cycle at confidence 0.95 / at 0, − 1 (positive: the confidence costs time).",
            "",
            "| task | bound | bzb | two-level |",
            "|---|---|---|---|",
        ]
        bound = {row["task"]: row["bound"] for row in rows}
        for task in sorted(
            {c[0] for c in costs}, key=lambda t: int(t.rsplit("_", 1)[-1]) if t[-1].isdigit() else 0
        ):
            got = {m: c for t, m, c in costs if t == task}
            cells = [
                _fmt(None if m not in got else 100 * got[m], "+.1f") + " %" for m in ("bzb", "two-level")
            ]
            lines.append(f"| {task} | {bound.get(task, '?')} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _commit() -> str:
    """The checkout's short commit, ``+changes`` when the library differs from it (a run on an
    uncommitted edit must not be credited to the commit)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "thermopt_core"], cwd=ROOT).returncode
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", type=int, default=20, help="generated tasks (default 20)")
    p.add_argument("--first-task", type=int, default=0, help="seed of the first generated task")
    p.add_argument(
        "--task-seeds",
        type=int,
        nargs="+",
        help="only these generated tasks' seeds (e.g. the thermally bound ones), instead of --tasks",
    )
    p.add_argument("--seeds", type=int, default=3, help="cell seeds per task and method (default 3)")
    p.add_argument(
        "--max-cycles", type=int, default=200, help="bzb / two-level cycle budget (default 200, the CLI's)"
    )
    p.add_argument(
        "--max-motions", type=int, default=12, help="generator's maximum motions per task (default 12)"
    )
    p.add_argument(
        "--uniform-cycles", type=int, default=30, help="budget of the uniform method alone (default 30)"
    )
    p.add_argument("--rerun-cycles", type=int, default=50, help="cycles of each answer's re-run (≥ 50)")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    p.add_argument(
        "--point-estimate",
        action="store_true",
        help="also run bzb / two-level at confidence 0 (the cost of the confidence), when the build has it",
    )
    p.add_argument(
        "--point-estimate-only",
        action="store_true",
        help="only the confidence-0 runs of bzb / two-level (then --render-only --point-estimate)",
    )
    p.add_argument(
        "--hot-nominal",
        action="store_true",
        help="thermally bound tasks with T_max below their own cycle (generate_case(hot_nominal=True))",
    )
    p.add_argument("-j", "--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--write", action="store_true", help="write BENCHMARKS.md even for a partial run")
    p.add_argument("--no-write", action="store_true", help="never write BENCHMARKS.md")
    p.add_argument("--render-only", action="store_true", help="re-render from benchmarks/out/unseen_tasks/")
    p.add_argument(
        "--resume", action="store_true", help="keep the runs already in benchmarks/out/unseen_tasks/"
    )
    args = p.parse_args(argv)
    for name in ("tasks", "seeds", "max_cycles", "uniform_cycles", "rerun_cycles", "jobs"):
        if getattr(args, name) < (2 if "cycles" in name else 1):
            p.error(f"--{name.replace('_', '-')}: too small ({getattr(args, name)})")
    out_dir = OUT / "unseen_tasks"
    t0 = time.perf_counter()
    specs = plan(args)
    if args.render_only:
        missing = [s["name"] for s in specs if not (out_dir / f"{s['name']}.json").is_file()]
        if missing:
            print(f"render-only: {len(missing)} planned runs have no record (left out): {missing[:6]}")
        records = [
            json.loads((out_dir / f"{s['name']}.json").read_text()) for s in specs if s["name"] not in missing
        ]
    else:
        records = []
        if args.resume:
            done = [s for s in specs if (out_dir / f"{s['name']}.json").is_file()]
            records = [json.loads((out_dir / f"{s['name']}.json").read_text()) for s in done]
            specs = [s for s in specs if s not in done]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(execute_run, s, str(out_dir)): s for s in specs}
            for fut in as_completed(futures):
                rec = fut.result()
                records.append(rec)
                rr = rec["rerun"]
                print(
                    f"{rec['spec']['name']}: {rec['cycles']} cycles, re-run {rr['mean_s']:.3f} s, "
                    f"excess {rr['true_excess_k']:+.2f} K, events {rr['event_cycles']}, "
                    f"{rec['wall_s']:.0f} s wall",
                    flush=True,
                )
    summary = summarise(records)
    meta = {
        "command": "python benchmarks/unseen_tasks.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        # the runs' own commits; records from before they carried one say where it was rendered
        "commit": ", ".join(sorted({r["commit"] for r in records if r.get("commit")}))
        or f"unknown (rendered at {_commit()}; the runs did not record theirs)",
        "date": dt.date.today().isoformat(),
        "machine": machine(),
        "runs": len(records),
        # --render-only: the runs' own wall times summed (what one worker would take)
        "wall_s": sum(r["wall_s"] for r in records) if args.render_only else time.perf_counter() - t0,
        "jobs": 1 if args.render_only else args.jobs,
        "task_seeds": task_seeds(args),
        "seeds": args.seeds,
        "max_cycles": args.max_cycles,
        "uniform_cycles": args.uniform_cycles,
        "rerun_cycles": args.rerun_cycles,
        "max_motions": args.max_motions,
        "hot_nominal": args.hot_nominal,
    }
    text = render(summary, meta)
    OUT.mkdir(exist_ok=True)
    (OUT / "unseen_tasks.md").write_text(text)
    print(text)
    full = (
        not args.task_seeds
        and args.tasks >= 20
        and args.seeds >= 3
        and set(args.methods) == set(METHODS)
        and args.max_motions >= 12
        and not args.hot_nominal
    )
    if not args.no_write and (full or args.write):
        replace_section(SECTION, text)
        print(f"wrote the section to {ROOT / 'BENCHMARKS.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
