"""Path-dynamics coefficients (report eq. 37) on 200 λ points of a 6-DOF path.

Target (issue 2): under 2 ms on the development machine. Also reports the ratio to a
per-point Python loop over ``pinocchio.rnea`` (the obvious implementation).

    .venv/bin/python benchmarks/path_coefficients.py
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from _common import machine, median_time

from thermopt_core.path import LinearPath, ViaPointPath, path_coefficients
from thermopt_core.robot import default_rx90


def _loop(robot, path, lam):
    s = path.sample(lam)
    d = robot.model.createData()
    z = np.zeros(6)
    for i in range(lam.size):
        g = pin.rnea(robot.model, d, s.q[i], z, z)
        pin.rnea(robot.model, d, s.q[i], z, s.dq[i]) - g
        pin.rnea(robot.model, d, s.q[i], s.dq[i], s.ddq[i]) - g


def main() -> None:
    robot = default_rx90()
    lam = np.linspace(0, 1, 200)
    paths = {
        "linear": LinearPath(
            np.array([-2.0, -0.5, -1.8, -1.0, -0.6, -2.0]), np.array([2.0, 0.6, -0.4, 1.2, 1.0, 2.5])
        ),
        "via-points": ViaPointPath(
            np.array(
                [
                    [-2.0, -0.5, -1.8, -1.0, -0.6, -2.0],
                    [0.0, 0.3, -1.0, 0.5, 0.5, 0.0],
                    [2.0, 0.6, -0.4, 1.2, 1.0, 2.5],
                ]
            )
        ),
    }
    print(f"machine: {machine()}")
    for name, path in paths.items():
        t = median_time(lambda p=path: path_coefficients(robot, p, lam), repeat=200)
        t_loop = median_time(lambda p=path: _loop(robot, p, lam), repeat=30)
        print(
            f"{name:>11}: coefficients on 200 λ points {t * 1e3:.3f} ms (median of 200); "
            f"per-point rnea loop {t_loop * 1e3:.3f} ms; speed-up {t_loop / t:.1f}×"
        )


if __name__ == "__main__":
    main()
