"""Independent checks of benchmarks/gain_ceiling.py's answers (reads its --json records).

    PYTHONPATH=. .venv/bin/python benchmarks/gain_ceiling_check.py ceilings.json

Every answer is rebuilt from the record (uniform: ln f; two-level: the resources x, the limit
margins, the true part masses, the planner) and run on a *fresh* noiseless SimulatedCell; its
constraints are read with the library's own ``CellProblem.measured`` (thermal at the record's
confidence, the motions' peak torques and velocities: the catalogue limits equal the hardware's),
its events from the cell. Uniform: also ln f + 1e-4 (must break a constraint). The expected t_c is
recomputed (deterministic part + ExpectedWaits).
"""

import json
import sys

import numpy as np

from thermopt_core.cell import CellSettings, SimulatedCell
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.expected import ExpectedWaits, deterministic_time_s
from thermopt_core.optimize.factor_search import UniformFactor
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import default_rx90, simulated_hardware_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def case_of(record: dict):
    """The generated task of a ``gain_ceiling.py`` record (``generated_N``, hot-nominal or not)."""
    seed = int(record["task"].removeprefix("generated_"))
    if record.get("hot_nominal"):
        return generate_case(seed, max_motions=12, bound="thermal", hot_nominal=True)
    return generate_case(seed, max_motions=12)


def run(case, problem, cmd, planner):
    cell = SimulatedCell(
        case.task,
        planner_robot=planner,
        thermal_model=problem.thermal,
        settings=CellSettings(noise=False, plc_jitter=False),
        seed=123,
    )
    m = cell.execute(cmd)
    c, temp = problem.measured(m, cmd)
    nt = problem.thermal.n_points
    tc = deterministic_time_s(m) + ExpectedWaits(case.task).total_s
    return tc, c, temp, list(m.events), nt


def main(path):
    rows = json.load(open(path))
    for r in rows:
        case = case_of(r)
        thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
        conf = r["confidence"]
        tmax = float(np.max(thermal.t_max_c))
        for key in ("uniform", "uniform_strict"):
            u = r[key]
            p = UniformFactor(case.task, default_rx90(), thermal, confidence=conf)
            out = []
            for du in (0.0, 1e-4):
                tc, c, temp, ev, nt = run(case, p, p.command(np.array([u["ln_factor"] + du])), None)
                out.append((tc, float(np.max(c[:nt])), float(np.max(c[nt:])), ev, float(np.max(temp)) - tmax))
            (tc, ct, cl, ev, ex), (_, ct2, cl2, ev2, _) = out
            print(
                f"{r['task']} {key:15s} f={np.exp(u['ln_factor']):.5f} t_c={tc:.4f} (rec {u['t_c']:.4f}) "
                f"thermal {ct:+.2e} limits {cl:+.2e} events {len(ev)} point T-Tmax {ex:+.4f} K | "
                f"f·e^1e-4: thermal {ct2:+.2e} limits {cl2:+.2e} events {len(ev2)}"
            )
        for key, planner in (
            ("two_level", simulated_hardware_rx90()),
            ("two_level_catalogue", default_rx90()),
        ):
            if key not in r:
                continue
            t = r[key]
            p = TwoLevelResources(case.task, planner, thermal, confidence=conf)
            p.set_part_masses(
                {m.grip_index: m.true_payload_kg for m in case.task.resolve() if m.grip_index is not None}
            )
            p.set_limit_margins(t["limit_margins"])
            cmd = p.command(np.array(t["x"]))
            tc, c, temp, ev, nt = run(case, p, cmd, planner)
            bound = thermal.t_max_c + c[:nt] * thermal.budget_rate
            print(
                f"{r['task']} {key:15s} t_c={tc:.4f} (rec {t['t_c']:.4f}) thermal {np.max(c[:nt]):+.2e} "
                f"limits {np.max(c[nt:]):+.2e} events {len(ev)} "
                f"bound T-Tmax {np.max(bound - thermal.t_max_c):+.4f} K "
                f"point T-Tmax {np.max(temp - thermal.t_max_c):+.4f} K"
            )


if __name__ == "__main__":
    main(sys.argv[1])
