"""Empirical check of the prediction band (docs/thermal.md §4): does ``predict_upper`` at confidence c hold
the plant's TRUE stabilised temperature of new cycles near T_max in a share c of them?

Test cycles are excitation trajectories of another seed (:mod:`.experiments`, the random design), each
given the pause that puts the model's hottest predicted point ``margin`` K below T_max (margin drawn in
[0, ``spread_k``]): the cycles an optimiser ends at. Their truth is the plant's fixed point
(:meth:`ThermalPlant.steady_state`), with the torques the robot really needs (the simulated hardware).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..executor import LocalExecutor
from ..robot import RobotModel, simulated_hardware_rx90
from .design import choose_pause_fraction, paused_load
from .experiments import ExperimentSettings, _draw_excitations, _RobotSpec, _run_chunk, _TrajectoryChunk
from .model import ThermalModel
from .plant import CycleLoad, ThermalPlant

__all__ = ["BandCheck", "near_limit_cycles", "check_band"]


@dataclass(frozen=True)
class BandCheck:
    """Per test cycle (C,): its binding ``point``, the predicted, upper-bound and true stabilised temperature
    (°C) there, and the band's σ (K); ``confidence`` the level of ``upper_c``."""

    point: np.ndarray
    predicted_c: np.ndarray
    upper_c: np.ndarray
    true_c: np.ndarray
    std_k: np.ndarray
    confidence: float

    @property
    def coverage(self) -> float:
        """Share of cycles whose true temperature is ≤ the upper bound."""
        return float(np.mean(self.true_c <= self.upper_c))

    @property
    def z(self) -> np.ndarray:
        """Standardised errors (true − predicted)/σ, (C,): ~N(0, 1) (Student t) if the band is right."""
        return (self.true_c - self.predicted_c) / self.std_k


def near_limit_cycles(
    model: ThermalModel,
    n_cycles: int,
    seed: int,
    robot: RobotModel | None = None,
    spread_k: float = 5.0,
) -> tuple[list[CycleLoad], np.ndarray, np.ndarray]:
    """Up to ``n_cycles`` cycles whose hottest predicted point is within ``spread_k`` K under the model's
    T_max: the loads, ambients (C,) °C and binding points (C,). Cycles too cool even without a pause are
    dropped."""
    robot = robot or simulated_hardware_rx90()
    settings = ExperimentSettings(n_runs=n_cycles, seed=seed, design="random")
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
    trajs = tuple(_draw_excitations(robot, settings, rng))
    chunk = _TrajectoryChunk(_RobotSpec.of(robot), settings, trajs, True, True, True)
    with LocalExecutor() as serial:
        ((trajs, motions, holds),) = serial.map(_run_chunk, [chunk])
    margins = rng.uniform(0.0, spread_k, len(trajs))
    loads, ambients, points = [], [], []
    for tr, motion, hold, margin in zip(trajs, motions, holds, margins, strict=True):
        hot = model.with_limits(t_amb_c=tr.t_amb_c)
        f = int(np.argmax(hot.predict(motion.mean_sq_torque, motion.mean_sq_velocity) - hot.t_max_c))
        target = float(hot.t_max_c[f] - margin - tr.t_amb_c)
        p = choose_pause_fraction(model, motion, hold, f, target, 1e6, 0.99)
        load = paused_load(motion, hold, p / (1 - p) * motion.duration)
        pred = hot.predict(load.mean_sq_torque, load.mean_sq_velocity)
        f = int(np.argmax(pred - hot.t_max_c))
        if pred[f] < hot.t_max_c[f] - spread_k - 1e-9:
            continue
        loads.append(load)
        ambients.append(tr.t_amb_c)
        points.append(f)
    return loads, np.array(ambients), np.array(points, dtype=int)


def check_band(
    model: ThermalModel,
    plant: ThermalPlant,
    confidence: float,
    n_cycles: int = 60,
    seed: int = 1,
    robot: RobotModel | None = None,
) -> BandCheck:
    """The band of ``model`` at ``confidence`` against ``plant``'s truth on :func:`near_limit_cycles`."""
    loads, ambients, points = near_limit_cycles(model, n_cycles, seed, robot)
    pred, upper, true, std = [], [], [], []
    for load, t_amb, f in zip(loads, ambients, points, strict=True):
        m = model.with_limits(t_amb_c=t_amb)
        i2, v2 = load.mean_sq_torque, load.mean_sq_velocity
        pred.append(m.predict(i2, v2)[f])
        upper.append(m.predict_upper(i2, v2, confidence, load.mean_abs_velocity)[f])
        std.append(m.rise_std(i2, v2)[f])
        true.append(plant.representative(plant.steady_state(load, float(t_amb)))[f])
    return BandCheck(points, np.array(pred), np.array(upper), np.array(true), np.array(std), confidence)
