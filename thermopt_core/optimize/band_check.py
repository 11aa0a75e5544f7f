"""Coverage of the thermal band on a task's own cycles (docs/thermal.md §4, "model discrepancy").

``thermal/coverage.py`` checks the band on excitation cycles like the identification's; an optimiser,
though, ends on cycles of the *task*: its motions at derated or per-motion tuned descriptors, its pauses
and waits. Here a task's cell runs a set of such commands — one common factor on every descriptor (the
uniform baseline's family) and per-parameter random factors (bzb's) — and each identified model's bound,
applied to the measured Γ, q̇ as the optimiser applies it (PLC waits at their mean), is compared with the
plant's true stabilised temperature of the expected cycle, at the point binding the bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..cell import CycleCommand, SimulatedCell, Task
from ..cell.task import PlcWait
from ..robot import default_rx90
from ..thermal import ThermalModel
from .factor_search import UniformFactor
from .measured import measured_mean_abs_velocity, measured_mean_squares
from .problems import BangZeroBangTuning

__all__ = ["TaskCycle", "BandRow", "task_cycles", "band_rows"]


@dataclass(frozen=True)
class TaskCycle:
    """One command's measured means I, V (n,) and mean |q̇| W (n,) (waits at their mean) and the plant's
    true stabilised temperature (m,) °C of its expected cycle; ``label`` says which family it came from."""

    label: str
    mean_sq_torque: np.ndarray
    mean_sq_velocity: np.ndarray
    mean_abs_velocity: np.ndarray
    true_c: np.ndarray


@dataclass(frozen=True)
class BandRow:
    """One cycle against one model at its binding point: predicted, the plain upper bound (no mean |q̇|), the
    model's bound as the optimiser uses it (with the measured mean |q̇|), the truth (°C), the point, T_max;
    and the larger of the plain bound and the discrepancy GP's (the "max" combination), for comparison."""

    label: str
    point: int
    t_max_c: float
    predicted_c: float
    upper_plain_c: float
    upper_c: float
    true_c: float
    upper_max_c: float | None = None


def task_cycles(
    task: Task,
    thermal: ThermalModel,
    factors: Sequence[float] = (0.4, 0.6, 0.8, 1.0, 1.3, 1.7, 2.2),
    n_random: int = 6,
    seed: int = 0,
) -> list[TaskCycle]:
    """The task's cycles at uniform ``factors`` and ``n_random`` random per-parameter descriptors (each
    accel/vel/decel × a log-uniform factor in [0.5, 2.5], within the tuning's bounds), measured on a seeded
    cell (noise on, as the optimiser sees it). Commands the controller cannot plan are skipped."""
    robot = default_rx90()
    cell = SimulatedCell(task, thermal_model=thermal, seed=seed)
    uniform = UniformFactor(task, robot, thermal, confidence=0.0)
    bzb = BangZeroBangTuning(task, robot, thermal, confidence=0.0)
    lo, hi = bzb.bounds()
    rng = np.random.default_rng([seed, 0xBA0D])
    commands: list[tuple[str, CycleCommand]] = []
    for f in factors:
        commands.append((f"uniform {f:g}", uniform.command(np.array([np.log(f)]))))
    for r in range(n_random):
        x = np.clip(bzb.nominal() * np.exp(rng.uniform(np.log(0.5), np.log(2.5), lo.size)), lo, hi)
        commands.append((f"bzb random {r}", bzb.command(x)))
    waits = [w.expected_s for w in task.cycle if isinstance(w, PlcWait)]
    ran = []
    for label, command in commands:
        try:
            m = cell.execute(command)
        except Exception:  # noqa: BLE001 - a command the planner refuses is not a cycle to check
            continue
        uniform.hold_rates.observe(m)  # (a wait drawn as zero ticks takes the hold the others measured)
        ran.append((label, command, m))
    out = []
    stand_ins = uniform.wait_stand_ins()
    for label, command, m in ran:
        i2, v2 = measured_mean_squares(m, waits, stand_ins)
        w = measured_mean_abs_velocity(m, waits, stand_ins)
        out.append(TaskCycle(label, i2, v2, w, cell.expected_truth(command).stabilised_c))
    return out


def band_rows(model: ThermalModel, cycles: Sequence[TaskCycle], confidence: float = 0.95) -> list[BandRow]:
    """Each cycle against ``model`` (its T_max) at the point whose bound (as used) is nearest or most above
    T_max."""
    rows = []
    for c in cycles:
        pred = model.predict(c.mean_sq_torque, c.mean_sq_velocity)
        plain = model.predict_upper(c.mean_sq_torque, c.mean_sq_velocity, confidence)
        upper = model.predict_upper(c.mean_sq_torque, c.mean_sq_velocity, confidence, c.mean_abs_velocity)
        p = int(np.argmax(upper - model.t_max_c))
        gp = None
        u = model.uncertainty
        if u is not None and u.discrepancy is not None:
            k = model.quantile_factor(confidence)
            off = u.discrepancy_offset(c.mean_sq_torque, c.mean_sq_velocity, c.mean_abs_velocity, k)
            gp = float(max(plain[p], pred[p] + off[p]))
        rows.append(
            BandRow(
                c.label,
                p,
                float(model.t_max_c[p]),
                float(pred[p]),
                float(plain[p]),
                float(upper[p]),
                float(c.true_c[p]),
                gp,
            )
        )
    return rows
