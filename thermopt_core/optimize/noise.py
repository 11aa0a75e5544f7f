"""Noise allowances from the cell's own repeated cycles, not from constants of a shipped task.

A measured constraint of a repeated command scatters: thermal points are means of thousands
of noisy torque samples, peak torques are maxima of noisy samples, PLC waits jitter. A cycle
must measure inside each limit by a few σ of that scatter before it counts as inside (so that
running it again stays inside), and the safety screen asks the same of a prediction.

σ is estimated by pooling the within-group variance of every group of cycles that ran the
same command (the repeats of the nominal at the start, the incumbent's repeats on screened
cycles); its one-sided upper confidence bound (χ² on the pooled degrees of freedom) keeps a
few repeats from giving an optimistic figure. The allowance is ``z·σ_up``: a cycle measured
there is over the limit in expectation with probability Φ(−z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from ..errors import InvalidInput

__all__ = ["NoiseEstimate", "pooled_scatter", "allowance_from_scatter"]

# Φ(−3) = 0.13 %: a statistical choice (the false-acceptance rate), the same for every cell.
DEFAULT_Z = 3.0
# One-sided confidence of σ's upper bound.
DEFAULT_SIGMA_CONFIDENCE = 0.95


def pooled_scatter(groups: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """Pooled within-group standard deviation (m,) and its degrees of freedom.

    ``groups``: arrays (n_g, m) of the measured constraints of cycles that ran one command.
    """
    ss, dof = None, 0
    for g in groups:
        g = np.asarray(g, dtype=float)
        if g.ndim != 2 or g.shape[0] < 2:
            continue
        dev = ((g - g.mean(axis=0)) ** 2).sum(axis=0)
        ss = dev if ss is None else ss + dev
        dof += g.shape[0] - 1
    if ss is None or dof == 0:
        m = groups[0].shape[1] if groups and np.asarray(groups[0]).ndim == 2 else 0
        return np.full(m, math.nan), 0
    return np.sqrt(ss / dof), dof


def allowance_from_scatter(
    sigma: np.ndarray, dof: int, z: float = DEFAULT_Z, sigma_confidence: float = DEFAULT_SIGMA_CONFIDENCE
) -> np.ndarray:
    """z · σ_up with σ_up = σ̂·sqrt(dof / χ²_{1−conf}(dof)) (the upper confidence bound of σ)."""
    if dof < 1:
        raise InvalidInput("dof: need at least one degree of freedom (two cycles of one command)")
    factor = math.sqrt(dof / stats.chi2.ppf(1.0 - sigma_confidence, dof))
    return z * factor * np.asarray(sigma, dtype=float)


@dataclass
class NoiseEstimate:
    """The measured constraints of every executed cycle, grouped by the command that ran."""

    z: float = DEFAULT_Z
    sigma_confidence: float = DEFAULT_SIGMA_CONFIDENCE
    groups: dict[str, list[list[float]]] = field(default_factory=dict)

    def add(self, key: str, constraints: np.ndarray) -> None:
        self.groups.setdefault(key, []).append(np.asarray(constraints, dtype=float).tolist())

    def scatter(self) -> tuple[np.ndarray, int]:
        return pooled_scatter([np.asarray(v) for v in self.groups.values() if len(v) >= 2])

    @property
    def dof(self) -> int:
        return sum(max(len(v) - 1, 0) for v in self.groups.values())

    def allowance(self) -> np.ndarray:
        """(m,) the allowance of every constraint; :class:`ValueError` before any repeat."""
        sigma, dof = self.scatter()
        return allowance_from_scatter(sigma, dof, self.z, self.sigma_confidence)

    def to_dict(self) -> dict[str, Any]:
        return {"z": self.z, "sigma_confidence": self.sigma_confidence, "groups": self.groups}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NoiseEstimate:
        return cls(float(d["z"]), float(d["sigma_confidence"]), {k: list(v) for k, v in d["groups"].items()})
