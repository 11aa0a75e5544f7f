"""Core reproducer of review 16b item 3b: one corrupted cycle of the simulated cell.

usage: outlier_core.py CYCLE SCALE MODE [SEED] [MAX_CYCLES] [TASK] [METHOD]
MODE plain: every torque of that cycle x SCALE; spike: one sample of J1 at SCALE x its peak;
none: honest. Mirrors the review's job (bzb after the uniform baseline, 12 cycles, seed 4)."""

import dataclasses
import sys

import numpy as np

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


class CorruptedCell:
    """A simulated cell one of whose cycles reads wrong (a unit slip, or one sample's glitch)."""

    def __init__(self, cell, at, scale, mode):
        self._cell, self.at, self.scale, self.mode, self.n = cell, at, scale, mode, 0

    @property
    def task(self):
        return self._cell.task

    def __getattr__(self, name):
        return getattr(self._cell, name)

    def execute(self, command=None):
        m = self._cell.execute(command)
        k, self.n = self.n, self.n + 1
        if k != self.at or self.mode == "none":
            return m
        torque = np.array(m.torque, dtype=float)
        if self.mode == "plain":
            torque *= self.scale
        else:
            torque[100, 0] = self.scale * float(default_rx90().peak_torque[0])
        return dataclasses.replace(m, torque=torque)


def main():
    at, scale, mode = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    seed = int(sys.argv[4]) if len(sys.argv) > 4 else 4
    cycles = int(sys.argv[5]) if len(sys.argv) > 5 else 12
    task_name = sys.argv[6] if len(sys.argv) > 6 else "simple"
    method = sys.argv[7] if len(sys.argv) > 7 else "bzb"
    task, thermal = builtin_task(task_name), default_thermal_model()
    cell = CorruptedCell(SimulatedCell(task, thermal_model=thermal, seed=seed), at, scale, mode)
    problem = make_problem(method, task, default_rx90(), thermal)
    opt = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=cycles))
    res = opt.run()
    for r in opt.reports:
        print(
            r.cycle,
            r.phase,
            r.executed,
            "viol" if r.violation else "-",
            f"{r.cycle_time_s:.3f}",
            "allow",
            np.round(r.noise_allowance, 4).tolist(),
        )
    d = res.to_dict()
    print("gain", round(res.gain, 4), "status", d["status"], "|", d["status_message"], "|", res.stop_reason)
    print("violations", res.violations, "outliers", d.get("noise_outliers"))


if __name__ == "__main__":
    main()
