"""Constraint handling for a derivative-free minimiser (report §5.2): each a strategy.

A strategy turns the measured cost f (the cycle time t_c) and constraints c ≤ 0 (eq. 7) into
one merit value Φ for the inner minimiser, and updates its own parameters between inner
minimisations (the outer iterations of Tables 3 and 4). State is plain data so a run can be
checkpointed.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InvalidInput

__all__ = [
    "ConstraintStrategy",
    "QuadraticPenalty",
    "ExponentialPenalty",
    "ExactL1Penalty",
    "AugmentedLagrangian",
    "make_strategy",
    "STRATEGIES",
]


class ConstraintStrategy(ABC):
    """Merit function Φ(f, c) and the outer-iteration update of its parameters."""

    name: str = ""

    @abstractmethod
    def merit(self, f: float, c: np.ndarray) -> float:
        """Φ for a measured cost ``f`` and constraints ``c`` (m,), feasible when c ≤ 0."""

    @abstractmethod
    def update(self, c: np.ndarray) -> bool:
        """After an inner minimisation ended at constraints ``c``: update; False when converged."""

    @property
    def exact(self) -> bool:
        """True when the strategy's minimiser is the constrained optimum for finite parameters."""
        return False

    @abstractmethod
    def state(self) -> dict[str, Any]:
        """The parameters, JSON-ready (reported every cycle, saved in checkpoints)."""

    @abstractmethod
    def load_state(self, state: dict[str, Any]) -> None: ...


def _arr(x: Any, m: int) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return np.full(m, float(a)) if a.ndim == 0 else a.copy()


@dataclass
class QuadraticPenalty(ConstraintStrategy):
    """Courant's penalty Φ = f + σ Σ max(c_i, 0)² (eq. 42) with σ ← 10σ (Table 3)."""

    n_constraints: int
    sigma: float = 1.0
    growth: float = 10.0
    # Stop when max(c, 0) ≤ tol (Table 3, iii). The shift of the penalty's minimiser is λ/(2σ):
    # smaller tolerances need σ so large that the merit's valley defeats a DFO model.
    tol: float = 1e-4
    sigma_max: float = float("inf")
    name: str = "quadratic"

    def merit(self, f: float, c: np.ndarray) -> float:
        return float(f + self.sigma * np.sum(np.maximum(c, 0.0) ** 2))

    def update(self, c: np.ndarray) -> bool:
        if np.max(c) <= self.tol or self.sigma >= self.sigma_max:
            return False
        self.sigma = min(self.sigma * self.growth, self.sigma_max)
        return True

    def state(self) -> dict[str, Any]:
        return {"sigma": self.sigma}

    def load_state(self, state: dict[str, Any]) -> None:
        self.sigma = float(state["sigma"])


@dataclass
class ExponentialPenalty(ConstraintStrategy):
    """Exponential penalty Φ = f + Σ (σ_i / k) e^{k c_i} (eq. 43 for k = 1).

    With fixed σ (``update_multipliers=False``) this is the report's inexact penalty. By default
    the σ_i act as multipliers, σ_i ← σ_i e^{k c_i} after each inner minimisation (the
    exponential multiplier method), which converges to the constrained optimum.
    """

    n_constraints: int
    sigma: np.ndarray | float = 50.0
    k: float = 1.0
    update_multipliers: bool = True
    tol: float = 1e-6
    name: str = "exponential"
    _last: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.sigma = _arr(self.sigma, self.n_constraints)

    @property
    def exact(self) -> bool:
        return self.update_multipliers

    def merit(self, f: float, c: np.ndarray) -> float:
        # Clipping keeps a badly infeasible first guess from overflowing the exponential.
        return float(f + np.sum(self.sigma / self.k * np.exp(np.minimum(self.k * np.asarray(c), 50.0))))

    def update(self, c: np.ndarray) -> bool:
        if not self.update_multipliers:
            return False
        c = np.asarray(c, dtype=float)
        self.sigma = self.sigma * np.exp(np.clip(self.k * c, -50.0, 50.0))
        # Settled when the active multipliers no longer change and the inactive ones are negligible.
        active = c > -self.tol
        return bool(np.max(c) > self.tol or np.any(np.abs(self.k * c[active]) > self.tol))

    def state(self) -> dict[str, Any]:
        return {"sigma": self.sigma.tolist(), "k": self.k}

    def load_state(self, state: dict[str, Any]) -> None:
        self.sigma = np.asarray(state["sigma"], dtype=float)
        self.k = float(state["k"])


@dataclass
class ExactL1Penalty(ConstraintStrategy):
    """Exact ℓ1 penalty Φ = f + σ Σ max(c_i, 0) (eq. 44): exact once σ exceeds the multipliers.

    Φ has a kink at the optimum, which derivative-free quadratic models handle poorly (report
    §5.2.2): the kink is rounded to σ·ε·log(1 + e^{c/ε}) with ε ← ε/10 after each inner
    minimisation, down to ``tol`` — the exact ℓ1 penalty in the limit. σ grows ×10 while the
    inner minimum is infeasible by more than ε.
    """

    n_constraints: int
    sigma: float = 10.0
    growth: float = 10.0
    epsilon: float = 1e-2
    tol: float = 1e-4
    name: str = "exact-l1"

    @property
    def exact(self) -> bool:
        return True

    def merit(self, f: float, c: np.ndarray) -> float:
        z = np.asarray(c, dtype=float) / self.epsilon
        return float(f + self.sigma * self.epsilon * np.sum(np.logaddexp(0.0, z)))

    def update(self, c: np.ndarray) -> bool:
        if np.max(c) > max(self.epsilon, self.tol):
            self.sigma *= self.growth
            return True
        if self.epsilon > self.tol:
            self.epsilon = max(self.tol, self.epsilon / 10)
            return True
        return False

    def state(self) -> dict[str, Any]:
        return {"sigma": self.sigma, "epsilon": self.epsilon}

    def load_state(self, state: dict[str, Any]) -> None:
        self.sigma = float(state["sigma"])
        self.epsilon = float(state["epsilon"])


@dataclass
class AugmentedLagrangian(ConstraintStrategy):
    """Powell–Hestenes–Rockafellar augmented Lagrangian for c ≤ 0 (eq. 45, Table 4).

        Φ = f + Σ_i [max(0, λ_i + σ_i c_i)² − λ_i²] / (2σ_i),

    i.e. f + ½ Σ σ_i max(c_i + θ_i, 0)² − const with the shift θ_i = λ_i/σ_i. After each inner
    minimisation, with ψ = ‖max(c, −λ/σ)‖∞ (zero at a KKT point): if ψ did not fall below a
    quarter of its last value, σ_i ← 10σ_i on the constraints that did not improve and the inner
    problem is solved again; otherwise λ_i ← max(0, λ_i + σ_i c_i). Report Table 5: σ = 100, λ = 0.
    """

    n_constraints: int
    sigma: np.ndarray | float = 100.0
    lam: np.ndarray | float = 0.0
    growth: float = 10.0
    tol: float = 1e-6
    sigma_max: float = float("inf")
    name: str = "augmented-lagrangian"
    psi_last: float = math.inf

    def __post_init__(self) -> None:
        self.sigma = _arr(self.sigma, self.n_constraints)
        self.lam = _arr(self.lam, self.n_constraints)

    @property
    def exact(self) -> bool:
        return True

    def merit(self, f: float, c: np.ndarray) -> float:
        c = np.asarray(c, dtype=float)
        shifted = np.maximum(0.0, self.lam + self.sigma * c)
        return float(f + np.sum((shifted**2 - self.lam**2) / (2 * self.sigma)))

    def _psi_vector(self, c: np.ndarray) -> np.ndarray:
        return np.abs(np.maximum(c, -self.lam / self.sigma))

    def update(self, c: np.ndarray) -> bool:
        c = np.asarray(c, dtype=float)
        psi_i = self._psi_vector(c)
        psi = float(psi_i.max())
        if psi <= self.tol:
            self.lam = np.maximum(0.0, self.lam + self.sigma * c)
            return False
        if psi > 0.25 * self.psi_last:
            grow = (psi_i > 0.25 * self.psi_last) & (self.sigma < self.sigma_max)
            if not grow.any():  # σ at its cap: update the multipliers instead
                self.lam = np.maximum(0.0, self.lam + self.sigma * c)
                self.psi_last = psi
                return True
            self.sigma = np.where(grow, np.minimum(self.sigma * self.growth, self.sigma_max), self.sigma)
            return True
        self.lam = np.maximum(0.0, self.lam + self.sigma * c)
        self.psi_last = psi
        return True

    def state(self) -> dict[str, Any]:
        return {"sigma": self.sigma.tolist(), "lambda": self.lam.tolist(), "psi_last": self.psi_last}

    def load_state(self, state: dict[str, Any]) -> None:
        self.sigma = np.asarray(state["sigma"], dtype=float)
        self.lam = np.asarray(state["lambda"], dtype=float)
        self.psi_last = float(state["psi_last"])


STRATEGIES = {
    "quadratic": QuadraticPenalty,
    "exponential": ExponentialPenalty,
    "exact-l1": ExactL1Penalty,
    "augmented-lagrangian": AugmentedLagrangian,
}


def make_strategy(name: str, n_constraints: int, **kwargs: Any) -> ConstraintStrategy:
    """A strategy by its CLI name (``quadratic``, ``exponential``, ``exact-l1``, ``augmented-lagrangian``)."""
    if name not in STRATEGIES:
        raise InvalidInput(f"penalty: unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}")
    return STRATEGIES[name](n_constraints=n_constraints, **kwargs)
