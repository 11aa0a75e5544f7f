"""The command line of benchmarks/profiles.py, and its OpenBLAS threads probe."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys


def _count_seed(parser: argparse.ArgumentParser, values: list[str], flag: str) -> tuple[int, int]:
    """N and SEED of ``--generated[-timing] [N [SEED]]`` (defaults 32, 2026), else a usage error."""
    if len(values) > 2:
        parser.error(f"{flag}: at most N and SEED, got {' '.join(values)}")
    try:
        count, seed = (int(v) for v in [*values, *["32", "2026"][len(values) :]])
    except ValueError:
        parser.error(f"{flag}: N and SEED must be integers, got {' '.join(values)}")
    if count < 1:
        parser.error(f"{flag}: N must be at least 1, got {count}")
    return count, seed


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The options of benchmarks/profiles.py (``--help`` lists them; without any: issue 4)."""
    parser = argparse.ArgumentParser(
        prog="benchmarks/profiles.py",
        description="Spline optimum benchmarks. Without options: issue 4 (built-in motions: solve time, "
        "analytic vs finite-difference gradients, toppra-derated). Runs with OPENBLAS_NUM_THREADS=1 "
        "unless it is set.",
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--generated",
        nargs="*",
        metavar="N_SEED",
        help="[N [SEED]] issue 15: N seeded generated motions (default 32, seed 2026): ours vs "
        "toppra-derated and COPP, every profile through the independent verifier, solve times "
        "(ms and ×reference)",
    )
    mode.add_argument(
        "--generated-timing",
        nargs="*",
        metavar="N_SEED",
        help="[N [SEED]] issue 15: our cold and warm solve times alone on the same motions "
        "(ms and ×reference)",
    )
    mode.add_argument(
        "--reference",
        action="store_true",
        help="time the fixed reference computation of benchmarks/_timing.py alone (median of 20, ms)",
    )
    mode.add_argument("--blas-probe", action="store_true", help=argparse.SUPPRESS)  # internal
    parser.add_argument(
        "--max-via",
        type=int,
        default=4,
        help="with --generated[-timing]: via-point motions through 2…MAX_VIA via points (default 4)",
    )
    parser.add_argument(
        "--via-fraction",
        type=float,
        default=0.4,
        help="with --generated[-timing]: the share of via-point motions (default 0.4)",
    )
    args = parser.parse_args(argv)
    if args.max_via < 2:
        parser.error(f"--max-via: at least 2, got {args.max_via}")
    if not 0.0 <= args.via_fraction <= 1.0:
        parser.error(f"--via-fraction: between 0 and 1, got {args.via_fraction}")
    for flag in ("generated", "generated_timing"):
        values = getattr(args, flag)
        if values is not None:
            setattr(args, flag, _count_seed(parser, values, "--" + flag.replace("_", "-")))
    return args


def blas_threads_probe(script: str, blas_var: str) -> str:
    """The first motion's solve time with OpenBLAS's default threads (one per core) and with one."""
    times: dict[str, list[float]] = {"default": [], "1": []}
    for _ in range(2):  # alternated, so both see the same load
        for key in times:
            env = {k: v for k, v in os.environ.items() if k != blas_var}
            if key != "default":
                env[blas_var] = key
            out = subprocess.run(
                [sys.executable, script, "--blas-probe"],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            times[key].append(float(out.stdout.split()[-1]))
    return (
        f"BLAS threads probe (first motion, median of 10, twice, load average {os.getloadavg()[0]:.1f}): "
        f"OpenBLAS default threads {' / '.join(f'{t:.1f}' for t in times['default'])} ms, "
        f"{blas_var}=1 {' / '.join(f'{t:.1f}' for t in times['1'])} ms"
    )
