"""The targeted identification design (docs/thermal.md §3): runs placed where the optima live.

A campaign of K runs is run in stages. The **pilot** (a share of the runs, moderate speeds and long pauses:
cool, safe, diverse) is identified first; each following **batch** of runs is then designed with the
model of every run before it. A targeted run has a *focus* point f (every point is the focus of the same
number of runs, its joint driven in the upper half of the speed range) and a target temperature for that
point, drawn near T_max; the model picks the run's pause so that its prediction meets the target while
no point is predicted above T_max + a cap. With pause fraction p of the cycle, the run's means are

    I = (1 − p)·I_m + p·g²,   V = (1 − p)·V_m,   W = (1 − p)·W_m

(I_m, V_m, W_m of the motion alone, g the holding torque at the pause pose), so point i's predicted rise
is c_i + (1 − p)·h_i with c_i = γ_i + A_i·g² and h_i = A_i·(I_m − g²) + B_i·V_m: the pause is found in
closed form, no inverse dynamics per candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import ThermalModel
from .plant import CycleLoad

__all__ = ["CampaignPlan", "choose_pause_fraction", "paused_load", "plan_campaign"]


@dataclass(frozen=True)
class CampaignPlan:
    """Per run (K,): ``stage`` (0 the pilot, 1.. the targeted batches), ``focus`` point (−1 in the pilot),
    ``target_fraction`` u ∈ (0, 1] of the way from ambient to T_max + overshoot; ``speed_range`` (K, n, 2)
    and ``pause_range`` (K, 2) fractions the trajectories are drawn in."""

    stage: np.ndarray
    focus: np.ndarray
    target_fraction: np.ndarray
    speed_range: np.ndarray
    pause_range: np.ndarray

    @property
    def n_stages(self) -> int:
        return int(self.stage.max()) + 1


def plan_campaign(
    k: int,
    n: int,
    speed_fraction: tuple[float, float],
    pause_fraction: tuple[float, float],
    pilot_fraction: float,
    batches: int,
    min_target_fraction: float,
    rng: np.random.Generator,
    min_pilot: int = 15,
) -> CampaignPlan | None:
    """The stages, focus points and target levels of K runs; None when K is too small to target (the pilot
    needs ``min_pilot`` runs and every point one targeted run)."""
    n_pilot = max(min_pilot, int(round(pilot_fraction * k)))
    if k < n_pilot + n:
        return None
    lo, hi = speed_fraction
    speed = np.tile(np.array([lo, hi], dtype=float), (k, n, 1))
    pause = np.tile(np.array(pause_fraction, dtype=float), (k, 1))
    # The pilot: at most 40 % of the top speed, at least 40 % of the cycle still: cool runs.
    speed[:n_pilot, :, 1] = max(lo, 0.4 * hi)
    pause[:n_pilot, 0] = max(pause_fraction[0], min(0.4, pause_fraction[1]))
    n_t = k - n_pilot
    stage = np.concatenate([np.zeros(n_pilot, int), 1 + (np.arange(n_t) * batches) // n_t])
    focus = np.full(k, -1)
    focus[n_pilot:] = rng.permutation(np.arange(n_t) % n)
    speed[np.arange(n_pilot, k), focus[n_pilot:], 0] = max(lo, 0.5 * hi)
    # Target levels stratified over (0, 1], dense near 1 (the optima sit at T_max): u = 1 − (1 − u₀)·w².
    w = (rng.permutation(n_t) + rng.random(n_t)) / n_t
    target = np.ones(k)
    target[n_pilot:] = 1 - (1 - min_target_fraction) * w**2
    return CampaignPlan(stage, focus, target, speed, pause)


def paused_load(motion: CycleLoad, hold_torque: np.ndarray, pause_s: float) -> CycleLoad:
    """The cycle ``motion`` followed by ``pause_s`` seconds holding ``hold_torque`` (n,) N·m, (the means
    weighted by time; module docstring)."""
    total = motion.duration + pause_s
    w = motion.duration / total
    g2 = np.asarray(hold_torque, dtype=float) ** 2
    return CycleLoad(
        w * motion.mean_sq_torque + (1 - w) * g2,
        w * motion.mean_sq_velocity,
        w * motion.mean_abs_velocity,
        total,
        motion.powered,
    )


def choose_pause_fraction(
    model: ThermalModel,
    motion: CycleLoad,
    hold_torque: np.ndarray,
    focus: int,
    target_rise_k: float,
    cap_rise_k: float,
    max_pause: float,
) -> float:
    """Pause fraction p ∈ [0, ``max_pause``] putting point ``focus``'s predicted rise at ``target_rise_k`` (K)
    with no point predicted above ``cap_rise_k``; p = 0 if even no pause stays below the target."""
    g2 = np.asarray(hold_torque, dtype=float) ** 2
    c = model.gamma + model.A @ g2
    h = model.A @ (motion.mean_sq_torque - g2) + model.B @ motion.mean_sq_velocity
    duty = 1.0
    if h[focus] > 0:
        duty = (target_rise_k - c[focus]) / h[focus]
    hot = h > 0
    if hot.any():
        duty = min(duty, float(np.min((cap_rise_k - c[hot]) / h[hot])))
    return float(1 - np.clip(duty, 1 - max_pause, 1.0))
