"""Modifier adaptation: the planner's models corrected by what the cell measured.

The models predict a candidate's cycle time and constraints before it runs; the cell measures
something else (an undeclared part, the true friction, the true thermal plant seen through the
identified model). A zero-order modifier — the offset between measurement and prediction —
corrects every later prediction: the safety screen refuses a candidate the corrected model
says is over a limit, and the start re-solves the corrected model (COBYLA, no cycle) from the
point just run, with that point's own offset (the local modifier of modifier-adaptation RTO).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .driver import InnerSolverSettings, penalty_method
from .penalties import make_strategy
from .problems import CellProblem, Prediction

__all__ = ["ModifierAdaptation"]


class ModifierAdaptation:
    """The offsets (measured − predicted) of the cycle time and of every constraint.

    ``ratio``: (n_constraints,) bool, the constraints of the form r − 1 ≤ 0 with r a ratio to a
    hard limit (peak torque, joint velocity). Their modifier is a *factor* k on the predicted
    ratio, r_corr = k·r_pred: what the model misses there (an undeclared part's inertia, the
    true friction) grows with the motion's speed, so a factor learnt on the slow nominal cycle
    extrapolates to the fast optimum far better than an offset. The others (thermal) get an
    additive offset.
    """

    def __init__(self, n_constraints: int, ratio: np.ndarray | None = None) -> None:
        self.bias_t = 0.0
        self.bias_c = np.zeros(n_constraints)
        self.scale = np.ones(n_constraints)
        self.ratio = np.zeros(n_constraints, dtype=bool) if ratio is None else np.asarray(ratio, dtype=bool)
        # The largest factor any executed cycle over a limit showed (a limit event, or a measured
        # ratio above the corrected prediction): re-anchoring never goes below it, so a candidate
        # like the one that passed the limit is screened instead of run again.
        self.floor = np.ones(n_constraints)
        self.n = 0

    def _factor(self, predicted_c: np.ndarray, measured_c: np.ndarray) -> np.ndarray:
        r_pred = np.maximum(np.asarray(predicted_c, dtype=float) + 1.0, 1e-6)
        return (np.asarray(measured_c, dtype=float) + 1.0) / r_pred

    def apply(self, predicted_c: np.ndarray) -> np.ndarray:
        """The corrected constraints for the model's predicted ones."""
        c = np.asarray(predicted_c, dtype=float)
        return np.where(self.ratio, (c + 1.0) * self.scale - 1.0, c + self.bias_c)

    def update(
        self,
        predicted_t: float,
        predicted_c: np.ndarray,
        measured_t: float,
        measured_c: np.ndarray,
        local: bool = False,
    ) -> None:
        """Learn from one executed cycle.

        Global (default): a running mean over the last ~10 cycles. ``local``: the offset at this
        point replaces what was learnt farther away, cautiously: in full where it shows less room
        than believed, halfway where it shows more (the offset varies with x, and the next point
        is closer to the limit).
        """
        offset = np.where(self.ratio, 0.0, np.asarray(measured_c, dtype=float) - np.asarray(predicted_c))
        factor = np.where(self.ratio, self._factor(predicted_c, measured_c), 1.0)
        if local:
            self.bias_c = np.where(offset > self.bias_c, offset, 0.5 * (self.bias_c + offset))
            self.scale = np.where(factor > self.scale, factor, 0.5 * (self.scale + factor))
            self.bias_t = measured_t - predicted_t
            self.n = max(self.n, 1)
        else:
            self.n += 1
            w = 1.0 / min(self.n, 10)
            self.bias_t += w * ((measured_t - predicted_t) - self.bias_t)
            self.bias_c += w * (offset - self.bias_c)
            self.scale += w * (factor - self.scale)
        self.scale = np.where(self.ratio, np.maximum(self.scale, self.floor), self.scale)

    def anchor(
        self, predicted_t: float, predicted_c: np.ndarray, measured_t: float, measured_c: np.ndarray
    ) -> None:
        """The modifier of the current operating point (the best point kept, with the mean of its
        repeats): the corrected model then reproduces what was measured there, and predicts the
        candidates around it with that point's own offset (zero-order modifier adaptation at the
        iterate, as in MA-RTO)."""
        self.bias_t = measured_t - predicted_t
        self.bias_c = np.where(self.ratio, 0.0, np.asarray(measured_c, dtype=float) - np.asarray(predicted_c))
        self.scale = np.where(self.ratio, np.maximum(self._factor(predicted_c, measured_c), self.floor), 1.0)
        self.n = max(self.n, 1)

    def raise_to(self, index: int, predicted_c: float, measured_c: float) -> None:
        """At least what one cycle measured at constraint ``index`` (over its limit there), from
        now on for a limit (:attr:`floor`), until the next anchor for the others."""
        if self.ratio[index]:
            k = float(self._factor(predicted_c, measured_c))
            self.floor[index] = max(self.floor[index], k)
            self.scale[index] = max(self.scale[index], k)
        else:
            self.bias_c[index] = max(self.bias_c[index], measured_c - predicted_c)

    def corrected(self, problem: CellProblem, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The corrected model's cycle time and constraints at x."""
        return self.correct(problem.predict(x))

    def correct(self, pred: Prediction) -> tuple[float, np.ndarray]:
        """The corrected cycle time and constraints of a model's prediction."""
        if not pred.plannable:
            return pred.cycle_time_s + self.bias_t, pred.constraints.copy()
        return pred.cycle_time_s + self.bias_t, self.apply(pred.constraints)

    def solve(
        self,
        problem: CellProblem,
        x: np.ndarray,
        margin: np.ndarray,
        evaluations: int,
    ) -> np.ndarray:
        """The corrected model's optimum near x, each constraint ``margin`` inside its limit,
        on the problem's search model, with at most ``evaluations`` predictions (the problem's
        ``search_evaluations`` when it has a cheap model).

        COBYLA sees the constraints itself, so from a point the offset says is infeasible it
        returns to the boundary instead of trading a small violation against time, as a
        penalty merit would.
        """
        model = problem.search_model()
        budget = problem.search_evaluations or min(problem.model_start_evaluations, evaluations)
        y = self._search(problem, model, x, margin, budget, rho_begin=0.05)
        if problem.search_evaluations is not None:
            # Searched on a cheap model (interpolated tables): the exact model has the last
            # word, and a short search on it from there removes what the interpolation missed.
            _, c = self.corrected(problem, y)
            if np.max(c + margin) > 0:
                y = self._search(problem, problem.predict, y, margin, 4 * y.size + 20, rho_begin=0.01)
        return y

    def _search(
        self,
        problem: CellProblem,
        model: Callable[[np.ndarray], Prediction],
        x: np.ndarray,
        margin: np.ndarray,
        evaluations: int,
        rho_begin: float,
    ) -> np.ndarray:
        lower, upper = problem.bounds()
        inner = InnerSolverSettings(solver="cobyla", rho_begin=rho_begin, rho_end=1e-4)

        def predicted(y: np.ndarray) -> tuple[float, np.ndarray]:
            f, c = self.correct(model(y))
            return f, c + margin

        res = penalty_method(
            predicted,
            x,
            lower,
            upper,
            make_strategy("augmented-lagrangian", problem.n_constraints),  # unused by COBYLA
            inner,
            max_evaluations=evaluations,
        )
        if res.x_best is not None:
            return res.x_best
        # No point strictly inside every margin (e.g. the spline's limits met to its own
        # tolerance): the one closest to feasible; the screen and the cell's measurement decide.
        if not res.evaluations:
            return x
        best = min(res.evaluations, key=lambda e: (float(np.max(e.c)), e.f))
        return np.asarray(best.x, dtype=float)

    def state(self) -> dict[str, Any]:
        return {
            "t": self.bias_t,
            "c": self.bias_c.tolist(),
            "scale": self.scale.tolist(),
            "floor": self.floor.tolist(),
            "n": self.n,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.bias_t, self.n = float(state["t"]), int(state["n"])
        self.bias_c = np.asarray(state["c"], dtype=float)
        self.scale = np.asarray(state["scale"], dtype=float)
        self.floor = np.asarray(state.get("floor", np.ones_like(self.scale)), dtype=float)
