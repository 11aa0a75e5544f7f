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

**One outlier cycle does not set everyone's allowance** (a review: one sample of J1 at 1.5×
its peak in one of the four nominal repeats made the peak-torque allowance 1.36 for the whole
run, and every candidate was refused). Per constraint and per group of at least three cycles,
the member farthest from the others is tested against them (a leave-one-out, *studentised
deleted residual*, the test behind Grubbs' statistic):

    t = (x_i − x̄_{−i}) / (s_{−i} · √(1 + 1/(n_g − 1)))

where x̄_{−i} is the mean of the group's other n_g − 1 cycles and s_{−i} the pooled scatter of
every cycle but x_i (the group's others and every other group, each without its own
outlier), on ν = dof − 1 degrees of freedom. Under Gaussian scatter t follows Student's t
with ν degrees of freedom exactly (x_i is independent of x̄_{−i} and s_{−i}), so the member is
an outlier when ``|t| > t_ν(1 − α / (2 n_g))``: Bonferroni over the group's members bounds the
chance that a clean group loses a cycle in that constraint by α = :data:`DEFAULT_OUTLIER_ALPHA`
= 0.1 % (a statistical choice, the same for every cell and task; two-sided, since a reading
far inside a limit inflates σ as much as one far over it). At most one cycle per group and
constraint is left out (a second wild cycle of the same command is a scatter, not an
outlier), none when the others do not scatter at all (a quantised read-out: no scale to judge
by), and none in a group of two (which of the two is wild cannot be told).

What leaving it out means:

* **σ and its bound**: the excluded value contributes neither its square nor its degree of
  freedom, so σ_up is the χ² bound on the cycles that remain (one dof fewer, a larger factor):
  exactly the allowance the run would use had that cycle never run. It is never made smaller
  than the other cycles honestly support.
* **the command's mean** (the kept test, the modifier's anchor at the best point, the
  velocity read-out bias at the nominal) is the mean of its other cycles.
* **the outlier still counts against its own command**: the cycle stays a violation if it
  measured over a limit (and any limit event stays an event: events are not measured
  constraints and are never excluded), and a command one of whose excluded cycles is on the
  unsafe side and not inside that limit by the allowance is not kept (see
  :meth:`NoiseEstimate.unsafe_outlier`). An outlier of the nominal repeats leaves the nominal's
  mean and σ, but the nominal is then not an answer; the other commands are judged with the
  scatter the clean repeats measured.
* every exclusion is listed (:meth:`NoiseEstimate.outliers`: command, cycle, constraint, value,
  the others' mean, t and its critical value) in each cycle's report and the result
  (``noise_outliers``). The test is re-run on every cycle with all the data: a cycle excluded
  early is taken back if later repeats show a scatter that explains it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from ..errors import InvalidInput

__all__ = [
    "NoiseEstimate",
    "pooled_scatter",
    "robust_scatter",
    "RobustScatter",
    "allowance_from_scatter",
    "DEFAULT_OUTLIER_ALPHA",
]

# Φ(−3) = 0.13 %: a statistical choice (the false-acceptance rate), the same for every cell.
DEFAULT_Z = 3.0
# One-sided confidence of σ's upper bound.
DEFAULT_SIGMA_CONFIDENCE = 0.95
# The chance that a clean group (Gaussian scatter) has one of its cycles excluded in a given
# constraint: the false-alarm rate of the outlier test (Bonferroni over the group's members).
DEFAULT_OUTLIER_ALPHA = 1e-3
# Fixed-point passes of the test (each group is tested against the others without their outliers).
_MAX_PASSES = 5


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


@dataclass(frozen=True)
class RobustScatter:
    """The pooled scatter with each group's outlier (per constraint) left out.

    ``sigma`` (m,), ``dof`` (m,) int; ``excluded[g]`` (n_g, m) bool; ``t`` and ``critical``
    (G, m) the test statistic of each group's farthest member and its critical value (NaN
    where the group was not tested)."""

    sigma: np.ndarray
    dof: np.ndarray
    excluded: list[np.ndarray]
    t: np.ndarray
    critical: np.ndarray


def _ss(g: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum of squares about the mean of the kept members (m,) and its dof (m,)."""
    n = keep.sum(axis=0)
    if keep.all():  # (the plain pooled σ's arithmetic, to the bit)
        return ((g - g.mean(axis=0)) ** 2).sum(axis=0) if g.shape[0] >= 2 else np.zeros(g.shape[1]), n - 1
    mean = np.where(n > 0, (g * keep).sum(axis=0) / np.maximum(n, 1), 0.0)
    ss = (((g - mean) ** 2) * keep).sum(axis=0)
    return np.where(n >= 2, ss, 0.0), np.maximum(n - 1, 0)


def robust_scatter(groups: list[np.ndarray], alpha: float = DEFAULT_OUTLIER_ALPHA) -> RobustScatter:
    """Pooled within-group σ per constraint, each group's outlier left out (module docstring).

    ``groups``: arrays (n_g, m); groups of one cycle carry no scatter (and are not tested).
    ``alpha``: the chance that a clean group loses a cycle in one constraint (0: no test)."""
    gs = [np.asarray(g, dtype=float) for g in groups]
    gs = [g for g in gs if g.ndim == 2 and g.shape[0] >= 1]
    if not gs:
        return RobustScatter(np.zeros(0), np.zeros(0, dtype=int), [], np.zeros((0, 0)), np.zeros((0, 0)))
    m = gs[0].shape[1]
    excluded = [np.zeros(g.shape, dtype=bool) for g in gs]
    t_all = np.full((len(gs), m), math.nan)
    crit_all = np.full((len(gs), m), math.nan)
    if alpha > 0:
        for _ in range(_MAX_PASSES):
            parts = [_ss(g, ~e) for g, e in zip(gs, excluded, strict=True)]
            ss_tot = sum(p[0] for p in parts)
            dof_tot = sum(p[1] for p in parts)
            changed = False
            for k, g in enumerate(gs):
                n = g.shape[0]
                if n < 3:
                    continue
                # The rest: every other group as it stands (without its own outliers).
                ss_rest, dof_rest = ss_tot - parts[k][0], dof_tot - parts[k][1]
                # (n, m): the mean of the others and their sum of squares about it, without member
                # i (directly: the update formula loses the others' scatter under a wild x_i).
                mean_others = np.empty_like(g)
                ss_others = np.empty_like(g)
                for i in range(n):
                    others = np.delete(g, i, axis=0)
                    mean_others[i] = others.mean(axis=0)
                    ss_others[i] = ((others - mean_others[i]) ** 2).sum(axis=0)
                nu = (n - 2) + dof_rest  # (m,)
                s2 = (np.maximum(ss_others, 0.0) + ss_rest) / np.maximum(nu, 1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (g - mean_others) / np.sqrt(s2 * (1.0 + 1.0 / (n - 1)))
                # Where the others do not scatter at all (beyond the rounding of equal readings)
                # there is no scale to judge by.
                t = np.where(np.sqrt(s2) > 1e-9 * np.abs(g).max(axis=0), t, 0.0)
                i = np.argmax(np.abs(t), axis=0)  # (m,) the farthest member
                t_max = np.abs(t[i, np.arange(m)])
                crit = stats.t.ppf(1.0 - alpha / (2.0 * n), np.maximum(nu, 1))
                new = np.zeros_like(excluded[k])
                flag = (t_max > crit) & (nu >= 1)
                new[i[flag], np.flatnonzero(flag)] = True
                t_all[k], crit_all[k] = t_max, crit
                if not np.array_equal(new, excluded[k]):
                    excluded[k], changed = new, True
            if not changed:
                break
    parts = [_ss(g, ~e) for g, e in zip(gs, excluded, strict=True)]
    ss_tot = sum(p[0] for p in parts)
    dof_tot = np.asarray(sum(p[1] for p in parts), dtype=int)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.where(dof_tot > 0, np.sqrt(ss_tot / np.maximum(dof_tot, 1)), math.nan)
    return RobustScatter(sigma, dof_tot, excluded, t_all, crit_all)


def allowance_from_scatter(
    sigma: np.ndarray,
    dof: int | np.ndarray,
    z: float = DEFAULT_Z,
    sigma_confidence: float = DEFAULT_SIGMA_CONFIDENCE,
) -> np.ndarray:
    """z · σ_up with σ_up = σ̂·sqrt(dof / χ²_{1−conf}(dof)) (the upper confidence bound of σ);
    ``dof`` one for all constraints or one each."""
    d = np.asarray(dof)
    if d.size == 0 or np.any(d < 1):
        raise InvalidInput("dof: need at least one degree of freedom (two cycles of one command)")
    factor = np.sqrt(d / stats.chi2.ppf(1.0 - sigma_confidence, d))
    return z * factor * np.asarray(sigma, dtype=float)


@dataclass
class NoiseEstimate:
    """The measured constraints of every executed cycle, grouped by the command that ran.

    ``cycles``: the run's cycle index of each entry (``None`` in checkpoints written before it
    existed); ``outlier_alpha``: the outlier test's false-alarm rate (0: the plain pooled σ)."""

    z: float = DEFAULT_Z
    sigma_confidence: float = DEFAULT_SIGMA_CONFIDENCE
    groups: dict[str, list[list[float]]] = field(default_factory=dict)
    cycles: dict[str, list[int | None]] = field(default_factory=dict)
    outlier_alpha: float = DEFAULT_OUTLIER_ALPHA
    _cache: RobustScatter | None = field(default=None, init=False, repr=False, compare=False)
    _cache_keys: list[str] = field(default_factory=list, init=False, repr=False, compare=False)

    def replace(self, key: str, index: int, constraints: np.ndarray) -> None:
        """Measured constraints of the ``index``-th cycle of ``key`` judged again (a zero-tick PLC
        wait whose hold was measured later: :mod:`.wait_holds`)."""
        self.groups[key][index] = np.asarray(constraints, dtype=float).tolist()
        self._cache = None

    def add(self, key: str, constraints: np.ndarray, cycle: int | None = None) -> None:
        self.groups.setdefault(key, []).append(np.asarray(constraints, dtype=float).tolist())
        self.cycles.setdefault(key, [None] * (len(self.groups[key]) - 1)).append(cycle)
        self._cache = None

    def _robust(self) -> RobustScatter:
        if self._cache is None:
            keys = [k for k, v in self.groups.items() if len(v) >= 1]
            self._cache = robust_scatter([np.asarray(self.groups[k]) for k in keys], self.outlier_alpha)
            self._cache_keys = keys
        return self._cache

    def scatter(self) -> tuple[np.ndarray, np.ndarray]:
        """σ (m,) and its dof (m,), each group's outlier left out."""
        r = self._robust()
        return r.sigma, r.dof

    def excluded(self, key: str) -> np.ndarray:
        """(n, m) bool: which cycles of ``key`` are left out of σ and of its mean, per constraint."""
        r = self._robust()
        if key not in self._cache_keys:
            n = len(self.groups.get(key, []))
            return np.zeros((n, len(self.groups[key][0]) if n else 0), dtype=bool)
        return r.excluded[self._cache_keys.index(key)]

    def mean(self, key: str) -> np.ndarray:
        """(m,) the mean of the cycles of ``key`` without their outliers; and how many, :meth:`count`."""
        g = np.asarray(self.groups[key], dtype=float)
        keep = ~self.excluded(key)
        if keep.all():
            return np.mean(g, axis=0)
        return (g * keep).sum(axis=0) / np.maximum(keep.sum(axis=0), 1)

    def count(self, key: str) -> np.ndarray:
        """(m,) how many cycles of ``key`` the mean of each constraint is over."""
        return (~self.excluded(key)).sum(axis=0)

    def clean_rows(self, key: str) -> np.ndarray:
        """(n,) bool: the cycles of ``key`` none of whose constraints is left out."""
        return ~self.excluded(key).any(axis=1)

    def unsafe_outlier(self, key: str, allowance: np.ndarray) -> np.ndarray:
        """(m,) bool: constraints in which an excluded cycle of ``key`` read above its group's other
        cycles and not inside the limit by ``allowance`` (c + allowance > 0): the command showed
        it can go there, so it is not kept (the scatter of the others is not its whole story)."""
        g = np.asarray(self.groups[key], dtype=float)
        ex = self.excluded(key)
        if not ex.any():
            return np.zeros(g.shape[1], dtype=bool)
        above = g > self.mean(key)
        over = g + np.asarray(allowance, dtype=float) > 0
        return (ex & above & over).any(axis=0)

    def outliers(self) -> list[dict[str, Any]]:
        """Every exclusion: command key, cycle (None if unknown), row, constraint index, value, the
        others' mean, |t| and its critical value at :attr:`outlier_alpha`."""
        r = self._robust()
        out = []
        for k, key in enumerate(self._cache_keys):
            ex = r.excluded[k]
            if not ex.any():
                continue
            g = np.asarray(self.groups[key], dtype=float)
            mean = self.mean(key)
            cyc = self.cycles.get(key, [])
            for row, j in zip(*np.nonzero(ex), strict=True):
                out.append(
                    {
                        "command": key,
                        "cycle": cyc[row] if row < len(cyc) else None,
                        "row": int(row),
                        "constraint": int(j),
                        "value": float(g[row, j]),
                        "others_mean": float(mean[j]),
                        "t": float(r.t[k, j]),
                        "critical": float(r.critical[k, j]),
                    }
                )
        return sorted(out, key=lambda d: (d["cycle"] if d["cycle"] is not None else -1, d["constraint"]))

    @property
    def dof(self) -> int:
        """Degrees of freedom of the plain pooled σ (every cycle); per constraint: :meth:`scatter`."""
        return sum(max(len(v) - 1, 0) for v in self.groups.values())

    def allowance(self) -> np.ndarray:
        """(m,) the allowance of every constraint; :class:`ValueError` before any repeat."""
        sigma, dof = self.scatter()
        return allowance_from_scatter(sigma, dof, self.z, self.sigma_confidence)

    def to_dict(self) -> dict[str, Any]:
        return {
            "z": self.z,
            "sigma_confidence": self.sigma_confidence,
            "groups": self.groups,
            "cycles": self.cycles,
            "outlier_alpha": self.outlier_alpha,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NoiseEstimate:
        """The inverse of :meth:`to_dict`. A checkpoint from before the outlier test (no
        ``outlier_alpha``) continues with it: its allowances then leave an outlier out too."""
        groups = {k: list(v) for k, v in d["groups"].items()}
        cycles = {k: list(v) for k, v in (d.get("cycles") or {}).items()}
        for k, v in groups.items():
            c = cycles.get(k, [])
            cycles[k] = (c + [None] * len(v))[: len(v)]
        return cls(
            float(d["z"]),
            float(d["sigma_confidence"]),
            groups,
            cycles,
            float(d.get("outlier_alpha", DEFAULT_OUTLIER_ALPHA)),
        )
