"""One simulated cycle of each built-in task with its nominal bang-zero-bang motions.

Target (issue 5): one `load_unload` cycle under 100 ms. The first cycle includes preparing the
profiles; later cycles reuse the controller's cache, as a real controller replaying a program.

    .venv/bin/python benchmarks/cell_cycle.py
"""

from __future__ import annotations

import time

from _common import machine, median_time

from thermopt_core.cell import BUILTIN_TASKS, SimulatedCell, builtin_task


def main() -> None:
    print(f"machine: {machine()}")
    for name in BUILTIN_TASKS:
        cell = SimulatedCell(builtin_task(name), seed=0)
        t0 = time.perf_counter()
        m = cell.execute()
        first = time.perf_counter() - t0
        cached = median_time(cell.execute, repeat=20, warmup=1)
        fresh = median_time(
            lambda n=name: SimulatedCell(builtin_task(n), seed=0).execute(), repeat=5, warmup=1
        )
        print(
            f"{name:>20}: t_c {m.cycle_time_s:6.2f} s, {m.t.size:5d} samples; "
            f"first cycle {first * 1e3:6.1f} ms, "
            f"new cell + cycle {fresh * 1e3:6.1f} ms, cached cycle {cached * 1e3:6.1f} ms (median)"
        )


if __name__ == "__main__":
    main()
