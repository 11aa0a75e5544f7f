"""The warm-up view: a cycle's predicted temperature per point over hours from cold, with its band.

T(t) = T_amb + ΔT·r(t) (:mod:`thermopt_core.thermal.transient`), ΔT the steady-state model's rise (eq. 1)
of the cycle's means; the band is 1.96σ of ΔT·r(t) from the identification's σ of ΔT and the transient's
σ of r(t). Shapes: N times, m points.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidInput
from ..thermal.model import ThermalModel, cycle_integrals
from ..thermal.transient import TransientModel

__all__ = ["warmup_view"]


def warmup_view(
    thermal: ThermalModel,
    transient: TransientModel,
    t: np.ndarray,
    torque: np.ndarray,
    velocity: np.ndarray,
    rise_std_k: np.ndarray,
    hours: float = 8.0,
    step_s: float = 60.0,
    tolerance_k: float = 1.0,
) -> dict[str, Any]:
    """The curves of a sampled cycle (t (N,), torque, velocity (N, n)) at ``thermal``'s ambient: times (h),
    temperature (N, m) °C, band (N, m) K, stabilised °C, time to within ``tolerance_k`` of it (h), T_max."""
    if not (np.isfinite(hours) and 0 < hours <= 72):
        raise InvalidInput(f"hours: must lie in (0, 72], got {hours}")
    if not (np.isfinite(step_s) and step_s > 0):
        raise InvalidInput(f"step_s: must be > 0 s, got {step_s}")
    i2, v2, tc = cycle_integrals(t, torque, velocity)
    i, v = i2 / tc, v2 / tc
    rise = thermal.rise(i, v)
    shares = transient.shares_for(thermal, i, v)
    times = np.arange(0.0, hours * 3600.0 + step_s / 2, step_s)
    curve = transient.predict_rise(rise, times, weights=shares)
    r = curve / np.where(np.abs(rise) > 1e-9, rise, 1.0)
    sd = np.sqrt(
        (r * np.asarray(rise_std_k, dtype=float)) ** 2 + (rise * transient.unit_response_std(times)) ** 2
    )
    # The time to within tolerance of the cycle's own shares: a bisection on its curve, finely sampled.
    fine = np.arange(0.0, 20 * float(transient.tau_s.max()), 10.0)
    fine_curve = transient.predict_rise(rise, fine, weights=shares)
    within = np.abs(fine_curve - rise) <= tolerance_k
    # The last time outside the tolerance, per point (0 when always within).
    last_out = np.array(
        [fine[np.flatnonzero(~within[:, j])[-1]] if (~within[:, j]).any() else 0.0 for j in range(rise.size)]
    )
    return {
        "t_h": (times / 3600.0).tolist(),
        "temperature_c": (thermal.t_amb_c + curve).tolist(),
        "band_k": (1.96 * sd).tolist(),
        "stabilized_c": (thermal.t_amb_c + rise).tolist(),
        "time_to_within_h": (last_out / 3600.0).tolist(),
        "tolerance_k": tolerance_k,
        "t_max_c": thermal.t_max_c.tolist(),
        "t_amb_c": thermal.t_amb_c.tolist(),
        "point_names": list(thermal.point_names),
        "time_constants_h": (transient.tau_s / 3600.0).tolist(),
        "time_constants_ci95_h": (transient.tau_ci95_s / 3600.0).tolist(),
    }
