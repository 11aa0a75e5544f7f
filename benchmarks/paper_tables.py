"""Report §6, Tables 6, 7 and 8, and a penalty/solver comparison, on the simulated cell (issue 6).

    .venv/bin/python benchmarks/paper_tables.py [--quick] [--jobs 2] [--no-write] [--only NAME ...]
    .venv/bin/python benchmarks/paper_tables.py --render-only   # re-render from benchmarks/out/

Every optimisation runs the cell in the loop (``CellOptimisation``) on a seeded
``SimulatedCell`` (seed 0, the CLI's default): the bang-zero-bang tuning (``BangZeroBangTuning``)
and the complete two-level algorithm (``TwoLevelResources``), with the default
``OptimisationConfig`` (NEWUOA + augmented Lagrangian, model-based start, safety screen) unless a
row says otherwise. The reference optima of Table 8 come from ``_paper_fk.py``. Runs go to a pool
of ``--jobs`` worker processes (longest first); each run's record is written to
``benchmarks/out/paper_tables/<name>.json``, the tables to ``benchmarks/out/paper_tables.md`` and,
for a full run, to the "Report §6 tables" section of ``BENCHMARKS.md`` (replaced, other sections kept).

**Cycles to convergence**: the first cycle after which the best feasible measured cycle time stays
within 0.1 % of the run's final best, counting every executed cycle from the nominal cycle 0
(screened cycles included: the cell ran them). Robot time and wall time are measured up to and
including that cycle; wall time includes building the problem and the model-based start.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

# One BLAS thread per worker: the pool provides the parallelism (set before numpy loads).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import machine, replace_section  # noqa: E402
from _paper_runs import RunSpec, execute_run, summarise  # noqa: E402

ROOT = HERE.parent
OUT = HERE / "out"
SECTION = "## Report §6 tables: cycles, gains, optimal profiles, penalties (issue 6)"

# The report's figures (Guilbert, Wieber & Joly 2006, Tables 6–8).
REPORT_T6 = {
    "pick_and_place": (12, 600, "30 min"),
    "pick_and_place_6kg": (12, 400, "30 min"),
    "load_unload": (54, 1800, "5 h"),
}
REPORT_T7 = {
    "pick_and_place": (6.52, 3.89, 0.40),
    "pick_and_place_6kg": (6.52, 4.66, 0.28),
    "load_unload": (8.12, 7.44, 0.084),
}
REPORT_T8 = {"simple": (7.91, 3.76, 3.68, 3.70), "pick_and_place": (6.52, 3.89, 3.72, 3.74)}

T_MAX_THERMAL_VARIANT = 54.0  # °C, pick_and_place made thermally bound (benchmark variant only)

COMPARISON = [
    ("AL + NEWUOA (default)", {}),
    ("quadratic + NEWUOA", {"penalty": "quadratic"}),
    ("exponential + NEWUOA", {"penalty": "exponential"}),
    ("exact-l1 + NEWUOA", {"penalty": "exact-l1"}),
    ("COBYQA (constraints native)", {"solver": "cobyqa"}),
    ("AL + BOBYQA", {"solver": "bobyqa"}),
    ("pure: AL + NEWUOA, no start, no screen", {"model_start": False, "safety_screen": False}),
    # The constraint handling alone, the cell a black box (the report's setting), each strategy:
    ("pure: quadratic + NEWUOA", {"penalty": "quadratic", "model_start": False, "safety_screen": False}),
    ("pure: exponential + NEWUOA", {"penalty": "exponential", "model_start": False, "safety_screen": False}),
    ("pure: exact-l1 + NEWUOA", {"penalty": "exact-l1", "model_start": False, "safety_screen": False}),
    ("pure: COBYQA", {"solver": "cobyqa", "model_start": False, "safety_screen": False}),
    ("pure: AL + BOBYQA", {"solver": "bobyqa", "model_start": False, "safety_screen": False}),
]


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in label.split(" (")[0].lower()).strip("_")


SEEDS = (0, 1, 2)  # the key runs are repeated with these cell seeds (robustness table)

# Diagnostic variants (not the default algorithm): what changes when one weakness is sidestepped.
VARIANTS = [
    # (name, task, method, config, problem attributes, what it shows)
    (
        "var_load_unload_stag169",
        "load_unload",
        "bzb",
        {"max_cycles": 1800, "stagnation_cycles": 169},
        {},
        "stagnation window 169 > NEWUOA's 2n+1 = 109 initial points",
    ),
    (
        "var_load_unload_start1800_stag169",
        "load_unload",
        "bzb",
        {"max_cycles": 1800, "stagnation_cycles": 169},
        {"model_start_evaluations": 1800},
        "and a model-based start of 1800 model evaluations (no cycles) instead of 400",
    ),
    (
        "var_pick_and_place_9_two_level_margin",
        "pick_and_place_9",
        "two-level",
        {"max_cycles": 300, "screen_margin": -0.02},
        {},
        "two-level with `screen_margin = -0.02` (candidates need corrected c <= -0.02)",
    ),
    (
        "var_simple_two_level_margin",
        "simple",
        "two-level",
        {"max_cycles": 200, "screen_margin": -0.02},
        {},
        "two-level with `screen_margin = -0.02`",
    ),
]


def plan(quick: bool) -> tuple[list[RunSpec], list[dict[str, Any]], dict[str, float]]:
    """The cell runs, the reference-optimum jobs, and a rough cost per job (to schedule longest first)."""

    def budget(n: int) -> int:
        return max(40, n // 4) if quick else n

    main = [
        ("t6_pick_and_place", "pick_and_place", "bzb", 600, None),
        ("t6_pick_and_place_6kg", "pick_and_place_6kg", "bzb", 400, None),
        ("t6_load_unload", "load_unload", "bzb", 1800, None),
        ("t8_pick_and_place_9_bzb", "pick_and_place_9", "bzb", 600, None),
        ("t8_simple_two_level", "simple", "two-level", 200, None),
        ("t8_pick_and_place_9_two_level", "pick_and_place_9", "two-level", 300, None),
    ]
    for label, cfg in COMPARISON:
        main.append((f"cmp_simple_{_slug(label)}", "simple", "bzb", 300, None, cfg))
    if not quick:
        for label, cfg in COMPARISON:
            tag = f"pick_and_place_tmax{T_MAX_THERMAL_VARIANT:g}"
            main.append(
                (f"cmp_{tag}_{_slug(label)}", "pick_and_place", "bzb", 400, T_MAX_THERMAL_VARIANT, cfg)
            )
    repeated = {
        "t6_pick_and_place",
        "t6_pick_and_place_6kg",
        "t6_load_unload",
        "t8_simple_two_level",
        "t8_pick_and_place_9_two_level",
        "cmp_simple_al___newuoa",
        "cmp_simple_pure__al___newuoa__no_start__no_screen",
        f"cmp_pick_and_place_tmax{T_MAX_THERMAL_VARIANT:g}_al___newuoa",
    }
    specs = []
    for row in main:
        name, task, method, cycles, t_max = row[:5]
        cfg = row[5] if len(row) > 5 else {}
        for seed in SEEDS if (name in repeated and not quick) else (0,):
            suffix = "" if seed == 0 else f"_seed{seed}"
            specs.append(
                RunSpec(
                    name + suffix,
                    task,
                    method,
                    config={"max_cycles": budget(cycles), **cfg},
                    t_max_c=t_max,
                    seed=seed,
                )
            )
    for name, task, method, cfg, attrs, _ in VARIANTS if not quick else VARIANTS[:1]:
        cfg = {**cfg, "max_cycles": budget(cfg["max_cycles"])}
        specs.append(RunSpec(name, task, method, config=cfg, problem_attrs=attrs))
    grid, iterations = (5, 1) if quick else (11, 2)
    refs = [
        {"name": f"ref_{t}", "task": t, "grid": grid, "iterations": iterations}
        for t in ("simple", "pick_and_place_9")
    ]
    cost = {s.name: s.config["max_cycles"] * (3.0 if s.method == "two-level" else 0.3) for s in specs}
    cost.update({s.name: 2000.0 for s in specs if s.task == "load_unload"})
    cost.update({r["name"]: 300.0 for r in refs})
    return specs, refs, cost


def _reference_job(job: dict[str, Any], out_dir: str) -> dict[str, Any]:
    from _paper_fk import reference_optima

    out = reference_optima(job["task"], grid=job["grid"], iterations=job["iterations"])
    out["name"] = job["name"]
    path = Path(out_dir) / f"{job['name']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    return out


def _run_job(kind: str, payload: Any, out_dir: str) -> tuple[str, dict[str, Any]]:
    if kind == "run":
        rec = execute_run(payload, out_dir)
        return payload.name, rec
    return payload["name"], _reference_job(payload, out_dir)


# ----- formatting ---------------------------------------------------------------------------
def _s(x: float | None, nd: int = 3) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _dur(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def _hot(summary: dict[str, Any]) -> str:
    if summary["true_stab_c"] is None:
        return "–"
    t = summary["true_stab_c"][summary["true_hot_point"]]
    return f"{t:.1f} °C (pt {summary['true_hot_point'] + 1}, {summary['true_excess_k']:+.2f} K)"


def _stop(reason: str) -> str:
    return reason.split(":")[0]


def table6(runs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| task | parameters (report) | cycles to convergence (report) | robot time to conv. (report's"
        " duration) | wall time to conv. / whole run (CPU) | cycles run, stop | executed cycles over the"
        " measured constraint: to conv. / all | screened | bound by (at the best) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in REPORT_T6:
        for name in (f"t6_{task}",):
            if name not in runs:
                continue
            s = runs[name]["summary"]
            p, c, d = REPORT_T6[task]
            label = task
            lines.append(
                f"| {label} | {s['n_parameters']} ({p}) | {s['conv_cycles']} ({c}) | "
                f"{_dur(s['conv_robot_s'])} ({d}) | {_dur(s['conv_wall_s'])} / {_dur(s['wall_s'])} "
                f"({_dur(s['cpu_s'])}) | {s['cycles']}, {_stop(s['stop_reason'])} | "
                f"{s['conv_violations']} / {s['violations']} | {s['screened']} | {s['bound_by']} |"
            )
    return lines


def table7(runs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| task | nominal t_c (report) | optimised t_c (report) | gain (report) |"
        " true stabilised, hottest point vs T_max = 80 °C |",
        "|---|---|---|---|---|",
    ]
    for task, (n_r, o_r, g_r) in REPORT_T7.items():
        name = f"t6_{task}"
        if name not in runs:
            continue
        s = runs[name]["summary"]
        lines.append(
            f"| {task} | {s['nominal_s']:.3f} s ({n_r:.2f} s) | {s['optimised_s']:.3f} s ({o_r:.2f} s) | "
            f"{100 * s['gain']:.1f} % ({100 * g_r:.1f} %) | {_hot(s)} |"
        )
    return lines


def table8(runs: dict[str, dict[str, Any]], refs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| task | nominal (report) | optimised bang-zero-bang (report) | optimal profile, full knowledge"
        " of robot and cell, identified thermal model (report's definition): cell / continuous (report) |"
        " optimal profile, full knowledge and the true plant: cell / continuous | complete algorithm"
        " (report) | complete vs full knowledge: report's definition / true plant |"
        " true stabilised at the complete algorithm's best |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows = [
        ("simple", "cmp_simple_al___newuoa", "ref_simple", "t8_simple_two_level", "simple"),
        (
            "pick_and_place_9",
            "t8_pick_and_place_9_bzb",
            "ref_pick_and_place_9",
            "t8_pick_and_place_9_two_level",
            "pick_and_place",
        ),
    ]
    for task, bzb, ref, two, rep in rows:
        r = REPORT_T8[rep]
        b = runs.get(bzb, {}).get("summary")
        t = runs.get(two, {}).get("summary")
        fk = refs.get(ref, {}).get("full_knowledge")
        rd = refs.get(ref, {}).get("report_definition")
        nominal = b["nominal_s"] if b else (t["nominal_s"] if t else None)

        def gap(o, t=t):
            return (
                "–"
                if (o is None or t is None)
                else f"{100 * (t['optimised_s'] / o['cell_cycle_time_s'] - 1):+.2f} %"
            )

        def both(o):
            return f"{_s(o and o['cell_cycle_time_s'])} / {_s(o and o['cycle_time_continuous_s'])} s"

        lines.append(
            f"| {task} | {_s(nominal)} s ({r[0]:.2f} s) | {_s(b and b['optimised_s'])} s ({r[1]:.2f} s) | "
            f"{both(rd)} ({r[2]:.2f} s) | {both(fk)} | "
            f"{_s(t and t['optimised_s'])} s ({r[3]:.2f} s) | {gap(rd)} / {gap(fk)} | "
            f"{_hot(t) if t else '–'} |"
        )
    if "t6_pick_and_place" in runs:
        s = runs["t6_pick_and_place"]["summary"]
        r = REPORT_T8["pick_and_place"]
        lines.append(
            f"| pick_and_place (4 motions, reference) | {s['nominal_s']:.3f} s ({r[0]:.2f} s) | "
            f"{s['optimised_s']:.3f} s ({r[1]:.2f} s) | – ({r[2]:.2f} s) | – | – ({r[3]:.2f} s) | – | – |"
        )
    return lines


def table8_detail(runs: dict[str, dict[str, Any]], refs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| task | optimum of | planner's robot, thermal model | constraint | t_c on the cell (continuous) |"
        " true stabilised, hottest | peak-torque events on the true robot |",
        "|---|---|---|---|---|---|---|",
    ]
    what = {
        "model": (
            "the model-based start's problem",
            "catalogue, identified",
            "identified model, planner's torques",
        ),
        "cell": (
            "the complete algorithm's problem, noise-free",
            "catalogue, identified",
            "identified model, true torques",
        ),
        "report_definition": (
            "full knowledge of robot and cell (the report's definition)",
            "true robot, identified",
            "identified model, true torques",
        ),
        "full_knowledge": (
            "full knowledge and the true plant",
            "true robot, plant linearised at the optimum",
            "the plant itself",
        ),
    }
    for ref in ("ref_simple", "ref_pick_and_place_9"):
        if ref not in refs:
            continue
        out = refs[ref]
        for kind, (label, planner, cons) in what.items():
            if kind not in out:
                continue
            o = out[kind]
            stab = o["cell_true_stab_c"]
            k = max(range(len(stab)), key=lambda i: stab[i] - out["t_max_c"][i])
            lines.append(
                f"| {out['task']} | {label} | {planner} | {cons} | {o['cell_cycle_time_s']:.3f} s "
                f"({o['cycle_time_continuous_s']:.3f} s) | {stab[k]:.2f} °C (pt {k + 1}) | "
                f"{len(o['cell_events'])} motions |"
            )
    for name in ("t8_simple_two_level", "t8_pick_and_place_9_two_level"):
        if name in runs:
            s = runs[name]["summary"]
            lines.append(
                f"| {runs[name]['spec']['task']} | complete algorithm, {s['cycles']} cycles "
                f"({_stop(s['stop_reason'])}) | catalogue, identified | identified model, measured torques "
                f"| {s['optimised_s']:.3f} s | {_hot(s)} | {s['peak_torque_event_cycles']} cycles |"
            )
    return lines


def comparison(runs: dict[str, dict[str, Any]], tag: str) -> list[str]:
    lines = [
        "| method | cycles used, stop | cycles to conv. | executed cycles over the measured constraint |"
        " screened | final t_c (gain) | true stabilised at the best vs T_max |"
        " worst true excess, any cycle |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, _ in COMPARISON:
        name = f"cmp_{tag}_{_slug(label)}"
        if name not in runs:
            continue
        s = runs[name]["summary"]
        lines.append(
            f"| {label} | {s['cycles']}, {_stop(s['stop_reason'])} | {s['conv_cycles']} | "
            f"{s['violations']} | {s['screened']} | {_s(s['optimised_s'])} s ({100 * s['gain']:.1f} %) | "
            f"{_hot(s)} | "
            f"{s['max_true_excess_any_cycle_k']:+.2f} K |"
        )
    return lines


def diagnostics(runs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| run | first candidate (model-based start): ran, t_c, max measured c, true excess |"
        " strategy-parameter updates | screened before any feasible cycle | cycles with a true torque"
        " above peak | stop reason |",
        "|---|---|---|---|---|---|",
    ]
    for name in sorted(runs):
        s = runs[name]["summary"]
        f = s["first_candidate"]
        first = (
            "–"
            if f is None
            else f"{f['executed']}, {f['cycle_time_s']:.3f} s, {f['max_c']:+.3f}, {f['true_excess_k']:+.2f} K"
        )
        lines.append(
            f"| {name} | {first} | {s['penalty_updates']} | {s['screened_before_feasible']} | "
            f"{s['peak_torque_event_cycles']} | {s['stop_reason']} |"
        )
    return lines


def _seeds(runs: dict[str, dict[str, Any]], base: str) -> list[dict[str, Any]]:
    names = [base] + [f"{base}_seed{k}" for k in SEEDS if k != 0]
    return [runs[n]["summary"] for n in names if n in runs]


def robustness(runs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| run | seeds | optimised t_c | cycles to conv. | cycles run | executed cycles over the measured"
        " constraint | screened | true stabilised at the best − T_max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    bases = sorted({n.split("_seed")[0] for n in runs if "_seed" in n})
    for base in bases:
        ss = _seeds(runs, base)

        def col(key, fmt, ss=ss):
            return " / ".join("–" if x[key] is None else format(x[key], fmt) for x in ss)

        lines.append(
            f"| {base} | {' / '.join(str(k) for k in SEEDS[: len(ss)])} | {col('optimised_s', '.3f')} | "
            f"{col('conv_cycles', 'd')} | {col('cycles', 'd')} | {col('violations', 'd')} | "
            f"{col('screened', 'd')} | {col('true_excess_k', '+.2f')} K |"
        )
    return lines


def variants(runs: dict[str, dict[str, Any]]) -> list[str]:
    lines = [
        "| variant | what changes | optimised t_c | cycles to conv. / run, stop | executed cycles over the"
        " measured constraint | screened | wall time (CPU) | true stabilised at the best − T_max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    base = {
        "load_unload": "t6_load_unload",
        "pick_and_place_9": "t8_pick_and_place_9_two_level",
        "simple": "t8_simple_two_level",
    }
    rows, shown = [], set()
    for name, task, _method, _cfg, _attrs, what in VARIANTS:
        if name not in runs:
            continue
        if task not in shown and base[task] in runs:
            rows.append((f"{base[task]} (default)", "–", runs[base[task]]))
            shown.add(task)
        rows.append((name, what, runs[name]))
    for label, change, rec in rows:
        x = rec["summary"]
        excess = "–" if x["true_excess_k"] is None else f"{x['true_excess_k']:+.2f} K"
        lines.append(
            f"| {label} | {change} | {_s(x['optimised_s'])} s | {x['conv_cycles']} / {x['cycles']}, "
            f"{_stop(x['stop_reason'])} | {x['violations']} | {x['screened']} | {_dur(x['wall_s'])} "
            f"({_dur(x['cpu_s'])}) | {excess} |"
        )
    return lines


def targets(runs: dict[str, dict[str, Any]], refs: dict[str, dict[str, Any]]) -> list[str]:
    lines = ["| target | figures (seeds 0 / 1 / 2 where repeated) | met |", "|---|---|---|"]
    for task, base in (
        ("simple", "t8_simple_two_level"),
        ("pick_and_place_9", "t8_pick_and_place_9_two_level"),
    ):
        ref = refs.get(f"ref_{task}")
        ss = _seeds(runs, base)
        if ref is None or not ss:
            continue
        for kind, label, judged in (
            (
                "report_definition",
                "full knowledge of robot and cell, identified thermal model (report's definition)",
                True,
            ),
            (
                "full_knowledge",
                "full knowledge and the true plant (the identified model's error included)",
                False,
            ),
        ):
            if kind not in ref:
                continue
            fk = ref[kind]["cell_cycle_time_s"]
            gaps = [
                None if x["optimised_s"] != x["optimised_s"] else 100 * (x["optimised_s"] / fk - 1)
                for x in ss
            ]
            text = " / ".join("no feasible cycle" if g is None else f"{g:+.2f} %" for g in gaps)
            ok = all(g is not None and g <= 0.5 for g in gaps)
            verdict = ("yes" if ok else "no") if judged else f"{'yes' if ok else 'no'} (not the target)"
            lines.append(
                f"| {task}: complete algorithm within 0.5 % of the optimum with {label} ({fk:.3f} s) "
                f"| {text} | {verdict} |"
            )
    for task, (_, report_cycles, _) in REPORT_T6.items():
        ss = _seeds(runs, f"t6_{task}")
        if not ss:
            continue
        limit = report_cycles // 3
        text = " / ".join(f"{x['conv_cycles']} cycles, {x['violations']} over" for x in ss)
        ok = all(
            x["conv_cycles"] is not None and x["conv_cycles"] <= limit and x["violations"] == 0 for x in ss
        )
        lines.append(
            f"| {task}: convergence within {limit} cycles (a third of {report_cycles}), no executed cycle "
            f"over the measured constraint | {text} | {'yes' if ok else 'no'} |"
        )
    ss = _seeds(runs, "t6_load_unload")
    if ss:
        text = " / ".join(f"{_dur(x['wall_s'])} ({x['optimised_s']:.3f} s)" for x in ss)
        ok = all(x["wall_s"] < 300 for x in ss)
        lines.append(
            f"| load_unload (54 parameters) under 5 min of wall time | {text} | {'yes' if ok else 'no'} |"
        )
    over_best = [n for n, r in runs.items() if (r["summary"]["true_excess_k"] or -1) > 0.5]
    over_any = [n for n, r in runs.items() if r["summary"]["max_true_excess_any_cycle_k"] > 0.5]
    lines.append(
        f"| every true stabilised temperature ≤ T_max + 0.5 K, at each run's best | "
        f"{len(runs) - len(over_best)} of {len(runs)} runs; over: {', '.join(sorted(over_best)) or 'none'} | "
        f"{'yes' if not over_best else 'no'} |"
    )
    lines.append(
        f"| the same over every executed cycle | {len(runs) - len(over_any)} of {len(runs)} runs; over: "
        f"{', '.join(sorted(over_any)) or 'none'} | {'yes' if not over_any else 'no'} |"
    )
    return lines


def git_state() -> str:
    """The last commit that touched the library, plus any uncommitted library files (with their sha1)."""
    paths = ["--", "thermopt_core", "pyproject.toml"]
    try:
        head = subprocess.run(
            ["git", "log", "-1", "--format=%h", *paths], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", *paths],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split("\n")
        files = [ln[3:] for ln in dirty if ln.strip()]
        sha = [f"{f} (sha1 {hashlib.sha1((ROOT / f).read_bytes()).hexdigest()[:12]})" for f in files]
        return f"library commit {head}" + (f" + uncommitted changes to {', '.join(sha)}" if files else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def render(runs, refs, meta: dict[str, Any]) -> str:
    cmd = ".venv/bin/python benchmarks/paper_tables.py" + (" --quick" if meta["quick"] else "")
    out = [
        SECTION,
        f"Command: `{cmd}` (`--jobs {meta['jobs']}` worker processes; total wall time"
        f" {_dur(meta['total_s'])}).",
        f"Machine: {meta['machine']} ({meta['date']}); code at {meta['code']}.",
        "Every cell is seeded: seed 0 (the CLI's default) in the main tables, seeds 0, 1, 2 in the"
        " robustness table; per-run records in `benchmarks/out/paper_tables/`.",
        "In parentheses: the report's figures. Our cell's tasks, limits and calibration are not the report's"
        " (docs/tasks.md, docs/thermal.md), so absolute times differ; compare ratios and behaviour.",
        "",
        "**Cycles to convergence**: the first cycle after which the best feasible measured t_c stays within"
        " 0.1 % of the run's final best, counting every executed cycle from the nominal cycle 0 (screened"
        " cycles included). Robot time: the sum of the executed cycle times up to it. Wall time includes"
        " building the problem and the model-based start.",
        "",
        "### Table 6 analogue: bang-zero-bang tuning, NEWUOA + augmented Lagrangian, default"
        " `OptimisationConfig` (model-based start, safety screen); budget = the report's cycle count",
        *table6(runs),
        "",
        "The pick-and-place tasks are torque-bound, not thermally bound: `bound by` is the constraint"
        " closest to active at the best cycle (measured, normalised; thermal points are `thermal:*`).",
        "",
        "### Table 7 analogue: nominal vs optimised cycle time (same runs)",
        *table7(runs),
        "",
        "### Table 8 analogue: optimised bang-zero-bang, optimal profiles with full knowledge,"
        " complete algorithm",
        *table8(runs, refs),
        "",
        "Two references. **Report's definition** (the target's): the report's \"truly optimal velocity"
        ' profiles" were computed from its models, the thermal constraint being the identified model'
        " (the report had no other truth); our analogue is the two-level optimum when the planner knows"
        " the robot and the cell exactly (true friction, true payloads, PLC waits at their mean) under"
        " that same constraint, the identified model on the true torques — the best the complete"
        " algorithm can reach, since the identified model *is* its constraint (eq. 7). **Full knowledge"
        " and the true plant** (stricter, not the report's): the planner"
        " is the true robot (hardware friction, true payloads) and plans with the true plant linearised at"
        " the operating point (A = ∂T/∂I, B = ∂T/∂V at fixed mean |q̇|, γ matching the plant there;"
        " re-linearised at the optimum once), and the resources are optimised against the plant's own"
        " stabilised temperature; the gap to it is the price of the identified model's error, which no"
        " measurement the optimiser has (torques, velocities, cycle times) can reveal."
        " `cell` = one noiseless cycle on the cell's 4 ms ticks (every motion is"
        " rounded up to whole ticks: +2 ms per motion on average, what the complete algorithm measures);"
        " `continuous` = the sum of the exact durations.",
        "",
        "Reference optima of the two-level problem (`benchmarks/_paper_fk.py`; per-motion tables of the"
        " spline sub-problem over the resource, PCHIP, SLSQP, exact re-solve at the optimum, the binding"
        " temperature set on T_max by a common resource shift, then one noiseless cell cycle on 4 ms ticks):",
        *table8_detail(runs, refs),
        "",
        "### Penalty and solver comparison: simple task (thermally bound), bang-zero-bang, 6 parameters",
        *comparison(runs, "simple"),
    ]
    tag = f"pick_and_place_tmax{T_MAX_THERMAL_VARIANT:g}"
    if any(k.startswith(f"cmp_{tag}") for k in runs):
        out += [
            "",
            f"### Penalty and solver comparison: pick_and_place with T_max = {T_MAX_THERMAL_VARIANT:g} °C"
            " (benchmark variant, `thermal.with_limits(t_max_c=54)` for the model and the cell; thermally"
            " bound at point 2), 12 parameters",
            *comparison(runs, tag),
        ]
    out += [
        "",
        "### Targets",
        *targets(runs, refs),
        "",
        "### Robustness: the key runs with cell seeds 0 / 1 / 2",
        *robustness(runs),
        "",
        "### Diagnostic variants (one weakness sidestepped at a time; not the default algorithm)",
        *variants(runs),
        "",
        "### Run diagnostics (every run above)",
        "`strategy-parameter updates`: cycles after which σ/λ (or ε) changed, i.e. outer iterations of"
        " the penalty method that completed within the cycle budget. `true excess`: the plant's"
        " stabilised temperature of that cycle minus T_max.",
        *diagnostics(runs),
    ]
    return "\n".join(out) + "\n"


def update_benchmarks_md(section: str) -> None:
    replace_section(SECTION, section, ROOT / "BENCHMARKS.md")


def _publish(runs, refs, meta: dict[str, Any], write: bool) -> None:
    text = render(runs, refs, meta)
    print()
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / ("paper_tables_quick.md" if meta["quick"] else "paper_tables.md")).write_text(text)
    if write:
        update_benchmarks_md(text)
        print("BENCHMARKS.md updated")


def _render_saved(out_dir: Path, args: argparse.Namespace) -> int:
    meta = json.loads((out_dir / "_meta.json").read_text())
    runs, refs = {}, {}
    for path in sorted(out_dir.glob("*.json")):
        if path.name.startswith("_"):
            continue
        rec = json.loads(path.read_text())
        if path.stem.startswith("ref_"):
            refs[path.stem] = rec
        else:
            rec["summary"] = summarise(rec)  # recomputed: the summary's definition may have changed
            runs[path.stem] = rec
    _publish(runs, refs, meta, write=not (meta["quick"] or args.no_write or meta.get("only")))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small budgets and grids, simple comparison only")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--no-write", action="store_true", help="do not update BENCHMARKS.md")
    ap.add_argument("--only", nargs="*", default=None, help="run only these job names (prefix match)")
    ap.add_argument(
        "--render-only", action="store_true", help="re-render the tables from the saved records, run nothing"
    )
    args = ap.parse_args(argv)
    out_dir = OUT / ("paper_tables_quick" if args.quick else "paper_tables")
    if args.render_only:
        return _render_saved(out_dir, args)
    wall0 = time.perf_counter()
    code_start = git_state()  # the library may be edited while the benchmark runs: compared at the end
    if not args.only:
        for old in out_dir.glob("*.json"):
            old.unlink()
    specs, ref_jobs, cost = plan(args.quick)
    jobs: list[tuple[str, Any, str]] = [("run", s, s.name) for s in specs] + [
        ("ref", r, r["name"]) for r in ref_jobs
    ]
    if args.only:
        jobs = [j for j in jobs if any(j[2].startswith(p) for p in args.only)]
    jobs.sort(key=lambda j: -cost.get(j[2], 0.0))
    runs: dict[str, dict[str, Any]] = {}
    refs: dict[str, dict[str, Any]] = {}
    print(f"machine: {machine()}; {len(jobs)} jobs on {args.jobs} workers", flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(_run_job, kind, payload, str(out_dir)): name for kind, payload, name in jobs}
        for fut in as_completed(futures):
            name, rec = fut.result()
            if name.startswith("ref_"):
                refs[name] = rec
                fk = rec["full_knowledge"]
                print(
                    f"[{_dur(time.perf_counter() - wall0):>8}] {name}: full knowledge "
                    f"{fk['cell_cycle_time_s']:.3f} s on the cell ({rec['wall_s']:.0f} s)",
                    flush=True,
                )
            else:
                runs[name] = rec
                s = rec["summary"]
                print(
                    f"[{_dur(time.perf_counter() - wall0):>8}] {name}: {s['nominal_s']:.3f} → "
                    f"{_s(s['optimised_s'])} s, {s['cycles']} cycles ({_stop(s['stop_reason'])}), "
                    f"conv {s['conv_cycles']}, viol {s['violations']}, screened {s['screened']}, "
                    f"wall {rec['wall_s']:.0f} s",
                    flush=True,
                )
    meta = {
        "quick": args.quick,
        "jobs": args.jobs,
        "total_s": time.perf_counter() - wall0,
        "machine": machine(),
        "date": dt.date.today().isoformat(),
        "code": code_start
        if git_state() == code_start
        else f"{code_start} at the start, {git_state()} at the end (changed during the run)",
        "only": args.only,
    }
    (out_dir / "_meta.json").write_text(json.dumps(meta, indent=1))
    _publish(runs, refs, meta, write=not (args.quick or args.no_write or args.only))
    return 0


if __name__ == "__main__":
    sys.exit(main())
