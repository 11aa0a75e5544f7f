"""What a measured cycle says: eq. 1's terms from the controller's samples, with every PLC wait at
its expected duration, the thermal constraints on the model's band, and each motion's peaks.

The functions of :class:`~.problems.CellProblem`'s measured side; pure (a cycle in, numbers out),
the hold memory of zero-tick waits passed in (:mod:`.wait_holds`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..cell import CycleMeasurement
from ..errors import InvalidInput
from ..thermal import ThermalModel
from ..thermal.model import cycle_integrals
from .wait_holds import sample_window

__all__ = [
    "measured_constraints",
    "measured_mean_abs_velocity",
    "measured_mean_squares",
    "motion_joint_peaks",
    "motion_peaks",
    "motion_peak_torques",
    "thermal_upper",
    "velocity_read_out_sigma",
]


def thermal_upper(
    thermal: ThermalModel,
    mean_sq_torque: np.ndarray,
    mean_sq_velocity: np.ndarray,
    confidence: float,
    mean_abs_velocity: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (1)'s stabilised temperature (°C, (m,)) bounded above at ``confidence``: the model's
    prediction band (parameter covariance and residual σ of the identification, raised by its
    discrepancy term for the cycle's mean |q̇| (n,) when given); the point estimate when
    ``confidence`` is 0 or the model carries no uncertainty."""
    if confidence > 0 and getattr(thermal, "has_uncertainty", False):
        return np.asarray(
            thermal.predict_upper(mean_sq_torque, mean_sq_velocity, confidence, mean_abs_velocity),
            dtype=float,
        )
    return thermal.predict(mean_sq_torque, mean_sq_velocity)


def measured_mean_abs_velocity(
    m: CycleMeasurement,
    wait_means_s: Sequence[float] | None = None,
    stand_ins: Sequence[np.ndarray | None] | None = None,
) -> np.ndarray:
    """mean |q̇_j| (n,) rad/s of a measured cycle with every PLC wait at its mean (the robot is still
    during a wait: its time only dilutes the mean; :func:`measured_mean_squares`, ``stand_ins``
    there)."""
    t = np.asarray(m.t, dtype=float)
    qd = np.abs(np.asarray(m.qd, dtype=float))
    w = 0.5 * ((qd[1:] + qd[:-1]) * np.diff(t)[:, None]).sum(axis=0)
    tc = float(t[-1] - t[0])
    waits = [seg for seg in m.segments if seg.kind == "plc_wait"]
    if wait_means_s and m.segments and len(waits) == len(wait_means_s):
        for k, (seg, mean) in enumerate(zip(waits, wait_means_s, strict=True)):
            rate = _wait_rates(m, seg, k, stand_ins)[2]
            extra = mean - (seg.end_s - seg.start_s)
            w = w + rate * extra
            tc += extra
    return w / tc


def _wait_rates(m: CycleMeasurement, seg, k: int, stand_ins) -> np.ndarray:
    """(3, n) the rates of Γ², q̇², |q̇| while the robot holds still through wait k (segment
    ``seg``): its own samples; for a wait drawn as zero ticks, ``stand_ins[k]`` if given
    (:mod:`.wait_holds`), else the sample before it."""
    i0, i1 = sample_window(m.t, seg.start_s, seg.end_s)
    if i1 <= i0:
        if stand_ins is not None and stand_ins[k] is not None:
            return np.asarray(stand_ins[k], dtype=float)
        # (the last sample of the motion that brought the robot there: still braking, a poor
        # stand-in that callers with a memory of the hold replace)
        i0, i1 = max(i0 - 1, 0), max(i0, 1)
    torque, qd = np.asarray(m.torque[i0:i1], dtype=float), np.asarray(m.qd[i0:i1], dtype=float)
    return np.stack([np.mean(torque**2, axis=0), np.mean(qd**2, axis=0), np.mean(np.abs(qd), axis=0)])


def measured_mean_squares(
    m: CycleMeasurement,
    wait_means_s: Sequence[float] | None = None,
    stand_ins: Sequence[np.ndarray | None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """mean(Γ²), mean(q̇²) (each (n,)) of a measured cycle with every PLC wait at its mean.

    ``wait_means_s``: the mean duration of each PLC wait, in cycle order. Each measured wait is
    then counted at its mean (its hold's ∫Γ², ∫q̇² scaled, t_c shifted): the plant's hours-long
    time constants average the waits of hundreds of cycles, so the stabilised temperature the
    limit is about is the mean cycle's, while a single cycle's jitter (a long wait cools, a
    short one heats) is noise of up to 0.02 of the budget on ``load_unload``. Without waits, or
    without the segments' timing, the cycle as measured. ``stand_ins``: per wait, the hold's
    rates (3, n) of Γ², q̇², |q̇| for a cycle where it was drawn as zero ticks and has no samples
    of its own (:mod:`.wait_holds`; None: the sample before it).
    """
    waits = [seg for seg in m.segments if seg.kind == "plc_wait"]
    i2, v2, tc = cycle_integrals(m.t, m.torque, m.qd)
    if wait_means_s and m.segments:
        if len(waits) != len(wait_means_s):
            raise InvalidInput(
                f"segments: the measurement has {len(waits)} PLC waits, the task {len(wait_means_s)}"
            )
        for k, (seg, mean) in enumerate(zip(waits, wait_means_s, strict=True)):
            # The robot holds still: the wait's samples give its rates of Γ² and q̇².
            rates = _wait_rates(m, seg, k, stand_ins)
            extra = mean - (seg.end_s - seg.start_s)
            i2 = i2 + rates[0] * extra
            v2 = v2 + rates[1] * extra
            tc += extra
    return i2 / tc, v2 / tc


def measured_constraints(
    thermal: ThermalModel,
    m: CycleMeasurement,
    wait_means_s: Sequence[float] | None = None,
    confidence: float = 0.0,
    stand_ins: Sequence[np.ndarray | None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (7) from measured traces (:func:`measured_mean_squares`, ``stand_ins`` there),
    normalised by t_c and the budgets, on the upper bound at ``confidence``
    (:func:`thermal_upper`); and the point-estimate stabilised T (°C)."""
    i2, v2 = measured_mean_squares(m, wait_means_s, stand_ins)
    temperature = thermal.predict(i2, v2)
    w = measured_mean_abs_velocity(m, wait_means_s, stand_ins)
    upper = thermal_upper(thermal, i2, v2, confidence, w)
    return (upper - thermal.t_max_c) / thermal.budget_rate, temperature


def motion_peak_torques(m: CycleMeasurement, peak_torque: np.ndarray, n_motions: int) -> np.ndarray:
    """(n_motions,) max over each motion's window of |Γ_j|/Γ_peak,j, sample by sample."""
    return motion_peaks(m, m.torque, peak_torque, n_motions, window=1)


def motion_peaks(
    m: CycleMeasurement, signal: np.ndarray, limit: np.ndarray, n_motions: int, window: int = 5
) -> np.ndarray:
    """(n_motions,) max over each motion's window of the ``window``-sample mean of |signal_j|/limit_j.

    ``signal`` (N, n) is one of the measurement's traces (torque or velocity) on its grid
    ``m.t``. The short mean keeps one noisy sample from reading as a limit breach; a real
    breach lasts many controller ticks (the profiles are smooth between their switches).
    """
    return np.max(motion_joint_peaks(m, signal, limit, n_motions, window), axis=1)


def motion_joint_peaks(
    m: CycleMeasurement, signal: np.ndarray, limit: np.ndarray, n_motions: int, window: int = 5
) -> np.ndarray:
    """(n_motions, n) per joint, the max over each motion's window of the ``window``-sample mean
    of |signal_j|/limit_j (:func:`motion_peaks` before the max over joints)."""
    kernel = np.ones(window) / window
    ratio = np.abs(signal) / np.asarray(limit)
    half = window // 2
    # The cycle repeats with period N − 1 samples (the last one, at t_c, is the next cycle's
    # first): the samples before its start are the end of the previous cycle.
    core = ratio[:-1] if ratio.shape[0] > 1 else ratio
    padded = np.pad(core, ((half, window - 1 - half), (0, 0)), mode="wrap")
    smooth = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(ratio.shape[1])], 1)
    if ratio.shape[0] > 1:
        smooth = np.vstack([smooth, smooth[:1]])
    if not any(seg.kind == "motion" for seg in m.segments):
        # A measurement without its segments' timing: every motion answers for the cycle's peak.
        return np.tile(np.max(smooth, axis=0), (n_motions, 1))
    out = np.full((n_motions, ratio.shape[1]), -np.inf)
    for seg in m.segments:
        if seg.kind != "motion" or seg.motion_index is None:
            continue
        i0, i1 = sample_window(m.t, seg.start_s, seg.end_s)
        i1 = min(max(i1, i0 + 1), smooth.shape[0])  # a motion shorter than a tick: its first sample
        out[seg.motion_index] = np.maximum(out[seg.motion_index], np.max(smooth[i0:i1], axis=0))
    missing = np.isinf(out[:, 0])
    if np.any(missing):
        raise InvalidInput(f"segments: the measurement has {int(np.sum(~missing))} of {n_motions} motions")
    return out


def velocity_read_out_sigma(m: CycleMeasurement) -> np.ndarray:
    """(n,) rad/s: each joint's velocity read-out noise σ, from the cycle's own samples.

    The second difference of the sampled q̇ (one controller period apart) is the noise's, with
    variance 6σ², wherever the true acceleration is constant over three samples — every
    sample but a few at each profile switch; the median absolute deviation (×1.4826 for a
    normal σ) leaves those out. The cell does not state its sensor noise, and a handful of
    repeats of one command measures the spread of a velocity limit's largest sample poorly
    (four nominal repeats of a review's wrist task read 1/10 of it): this is the floor of what
    a velocity reading can scatter, from thousands of samples.
    """
    qd = np.asarray(m.qd, dtype=float)
    if qd.ndim != 2 or qd.shape[0] < 5:
        return np.zeros(qd.shape[-1] if qd.ndim == 2 else 0)
    d2 = qd[2:] - 2.0 * qd[1:-1] + qd[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(6.0)
