"""Whether a thermal model from elsewhere (an import) can be a motor's: the checks its numbers must pass.

Eq. 1 is a sum of heats: a torque or a speed cannot cool a motor, so every entry of A and B is
≥ 0, and γ (the rise at rest: brakes, drive electronics) too. The temperatures are a factory's:
T_amb and T_max in the range a job's T_max may take (−50 … 250 °C). And a model whose rise at the
robot's peak torques and speeds held without a pause passes :data:`MAX_RISE_K` is no motor's either
(a 1e300 in A; it would also overflow every prediction). An identification of this library meets
all of them by construction (non-negative least squares); they guard the import boundary.
"""

from __future__ import annotations

import numpy as np

from .model import TEMPERATURE_RANGE_C, ThermalModel

__all__ = ["MAX_RISE_K", "model_problems"]
# The largest stabilised rise (K) a point may predict with every joint at its peak torque and
# velocity limit, continuously: a motor's insulation fails far below it.
MAX_RISE_K = 10_000.0


def model_problems(
    model: ThermalModel,
    peak_torque: np.ndarray | None = None,
    velocity_limit: np.ndarray | None = None,
) -> list[tuple[str, str]]:
    """(field, reason) for every way ``model`` cannot be a motor's (empty: plausible). With the
    robot's ``peak_torque`` and ``velocity_limit`` (n,), also the rise at both held continuously."""
    problems: list[tuple[str, str]] = []
    for name, arr in (("A", model.A), ("B", model.B)):
        bad = np.argwhere(arr < 0)
        if bad.size:
            i, j = (int(v) for v in bad[0])
            problems.append(
                (
                    f"{name}[{i}][{j}]",
                    f"{arr[i, j]:g} is negative: a joint's {'torque' if name == 'A' else 'speed'} cannot "
                    f"cool {model.point_names[i]} ({bad.shape[0]} negative entries)",
                )
            )
    for name, arr in (("gamma", model.gamma),):
        if np.any(arr < 0):
            i = int(np.argmin(arr))
            problems.append((f"{name}[{i}]", f"{arr[i]:g} K is negative: the rise at rest cannot be"))
    lo, hi = TEMPERATURE_RANGE_C
    for name, arr in (("t_amb", model.t_amb_c), ("t_max", model.t_max_c)):
        out = np.flatnonzero((arr <= lo) | (arr >= hi))
        if out.size:
            i = int(out[0])
            problems.append((f"{name}[{i}]", f"{arr[i]:.10g} °C is outside ({lo:g}, {hi:g}) °C"))
    if len(set(model.point_names)) != len(model.point_names):
        problems.append(("point_names", "two points have the same name"))
    if peak_torque is not None and velocity_limit is not None:
        with np.errstate(over="ignore", invalid="ignore"):
            rise = model.rise(np.asarray(peak_torque, float) ** 2, np.asarray(velocity_limit, float) ** 2)
        worst = int(np.nanargmax(np.where(np.isfinite(rise), rise, np.inf)))
        if not np.isfinite(rise[worst]) or rise[worst] > MAX_RISE_K:
            problems.append(
                (
                    "A",
                    f"{model.point_names[worst]} would rise by {rise[worst]:.3g} K with every joint at its "
                    f"peak torque and speed (more than {MAX_RISE_K:g} K: not a motor's model; a unit slip?)",
                )
            )
    return problems
