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

    A limit constraint is a max over joints; when the prediction and the measurement carry the
    per-joint ratios (:attr:`Prediction.joint_ratios`, (n_ratio, n)), each joint also gets its
    own factor (``joint_scale``, ``joint_floor``), and the corrected limit is the larger of the
    motion's factor on the predicted max and the max over joints of each joint's factor on its
    own prediction: a lightly loaded joint the model under-predicts (an undeclared tool on the
    wrist) passes its limit while the model's binding joint is another, and one factor on the
    max would understate it at the next, faster point. Only joints measured at a sizeable share
    (``relevant_share``) of the motion's measured max learn a factor of their own: one read
    mostly as sensor noise would extrapolate that noise with the speed.
    """

    relevant_share = 0.5

    def __init__(self, n_constraints: int, ratio: np.ndarray | None = None) -> None:
        self.bias_t = 0.0
        self.bias_c = np.zeros(n_constraints)
        self.scale = np.ones(n_constraints)
        self.ratio = np.zeros(n_constraints, dtype=bool) if ratio is None else np.asarray(ratio, dtype=bool)
        # The largest factor any executed cycle over a limit showed (a limit event, or a measured
        # ratio above the corrected prediction): re-anchoring never goes below it, so a candidate
        # like the one that passed the limit is screened instead of run again.
        self.floor = np.ones(n_constraints)
        self.rows = np.flatnonzero(self.ratio)  # constraint index of each joint_* row
        self.joint_scale: np.ndarray | None = None  # (n_ratio, n), from the first per-joint data
        self.joint_floor: np.ndarray | None = None
        self.n = 0

    def _joint_factor(self, predicted: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """(n_ratio, n) measured / predicted per joint where the joint is relevant, else 1."""
        pred = np.maximum(np.asarray(predicted, dtype=float), 1e-6)
        meas = np.asarray(measured, dtype=float)
        relevant = meas >= self.relevant_share * np.max(meas, axis=-1, keepdims=True)
        return np.where(relevant, meas / pred, 1.0)

    def _ensure_joints(self, n_joints: int) -> None:
        """The per-joint factors and floors at 1, from the first per-joint data on."""
        if self.joint_scale is None:
            self.joint_scale = np.ones((self.rows.size, n_joints))
            self.joint_floor = np.ones((self.rows.size, n_joints))

    def row_of(self, index: int) -> int:
        """The joint_* row of limit constraint ``index``."""
        return int(np.searchsorted(self.rows, index))

    def effective_scale(self) -> np.ndarray:
        """(n_constraints,) per limit constraint the largest factor it corrects by (its own, or
        any of its joints'), 1 for the others: how much of a limit a model prediction may use."""
        k = np.where(self.ratio, self.scale, 1.0)
        if self.joint_scale is not None:
            k[self.rows] = np.maximum(k[self.rows], np.max(self.joint_scale, axis=1))
        return k

    def _factor(self, predicted_c: np.ndarray, measured_c: np.ndarray) -> np.ndarray:
        r_pred = np.maximum(np.asarray(predicted_c, dtype=float) + 1.0, 1e-6)
        return (np.asarray(measured_c, dtype=float) + 1.0) / r_pred

    def apply(self, predicted_c: np.ndarray, joint_ratios: np.ndarray | None = None) -> np.ndarray:
        """The corrected constraints for the model's predicted ones (and, if known, the per-joint
        ratios behind the limits, (n_ratio, n))."""
        c = np.asarray(predicted_c, dtype=float)
        out = np.where(self.ratio, (c + 1.0) * self.scale - 1.0, c + self.bias_c)
        if joint_ratios is not None and self.joint_scale is not None:
            per_joint = np.max(self.joint_scale * np.asarray(joint_ratios, dtype=float), axis=1) - 1.0
            out[self.rows] = np.maximum(out[self.rows], per_joint)
        return out

    def update(
        self,
        predicted_t: float,
        predicted_c: np.ndarray,
        measured_t: float,
        measured_c: np.ndarray,
        local: bool = False,
        predicted_joint: np.ndarray | None = None,
        measured_joint: np.ndarray | None = None,
    ) -> None:
        """Learn from one executed cycle (``*_joint``: the per-joint limit ratios, (n_ratio, n)).

        Global (default): a running mean over the last ~10 cycles. ``local``: the offset at this
        point replaces what was learnt farther away, cautiously: in full where it shows less room
        than believed, halfway where it shows more (the offset varies with x, and the next point
        is closer to the limit).
        """
        offset = np.where(self.ratio, 0.0, np.asarray(measured_c, dtype=float) - np.asarray(predicted_c))
        factor = np.where(self.ratio, self._factor(predicted_c, measured_c), 1.0)
        joint = None
        if predicted_joint is not None and measured_joint is not None:
            joint = self._joint_factor(predicted_joint, measured_joint)
            self._ensure_joints(joint.shape[-1])
        if local:
            self.bias_c = np.where(offset > self.bias_c, offset, 0.5 * (self.bias_c + offset))
            self.scale = np.where(factor > self.scale, factor, 0.5 * (self.scale + factor))
            if joint is not None:
                js = self.joint_scale
                self.joint_scale = np.where(joint > js, joint, 0.5 * (js + joint))
            self.bias_t = measured_t - predicted_t
            self.n = max(self.n, 1)
        else:
            self.n += 1
            w = 1.0 / min(self.n, 10)
            self.bias_t += w * ((measured_t - predicted_t) - self.bias_t)
            self.bias_c += w * (offset - self.bias_c)
            self.scale += w * (factor - self.scale)
            if joint is not None:
                self.joint_scale = self.joint_scale + w * (joint - self.joint_scale)
        self.scale = np.where(self.ratio, np.maximum(self.scale, self.floor), self.scale)
        if self.joint_scale is not None:
            self.joint_scale = np.maximum(self.joint_scale, self.joint_floor)

    def anchor(
        self,
        predicted_t: float,
        predicted_c: np.ndarray,
        measured_t: float,
        measured_c: np.ndarray,
        predicted_joint: np.ndarray | None = None,
        measured_joint: np.ndarray | None = None,
    ) -> None:
        """The modifier of the current operating point (the best point kept, with the mean of its
        repeats): the corrected model then reproduces what was measured there, and predicts the
        candidates around it with that point's own offset (zero-order modifier adaptation at the
        iterate, as in MA-RTO)."""
        self.bias_t = measured_t - predicted_t
        self.bias_c = np.where(self.ratio, 0.0, np.asarray(measured_c, dtype=float) - np.asarray(predicted_c))
        self.scale = np.where(self.ratio, np.maximum(self._factor(predicted_c, measured_c), self.floor), 1.0)
        if predicted_joint is not None and measured_joint is not None:
            joint = self._joint_factor(predicted_joint, measured_joint)
            self._ensure_joints(joint.shape[-1])
            self.joint_scale = np.maximum(joint, self.joint_floor)
        self.n = max(self.n, 1)

    def raise_to(
        self,
        index: int,
        predicted_c: float,
        measured_c: float,
        predicted_joint: np.ndarray | None = None,
        measured_joint: np.ndarray | None = None,
    ) -> None:
        """At least what one cycle measured at constraint ``index`` (over its limit there), from
        now on for a limit (:attr:`floor`, and per joint when the (n_ratio, n) ratios are given),
        until the next anchor for the others."""
        if self.ratio[index]:
            k = float(self._factor(predicted_c, measured_c))
            self.floor[index] = max(self.floor[index], k)
            self.scale[index] = max(self.scale[index], k)
            if predicted_joint is not None and measured_joint is not None:
                row = self.row_of(index)
                kj = self._joint_factor(predicted_joint[row : row + 1], measured_joint[row : row + 1])[0]
                self._ensure_joints(kj.size)
                self.joint_floor[row] = np.maximum(self.joint_floor[row], kj)
                self.joint_scale[row] = np.maximum(self.joint_scale[row], kj)
        else:
            self.bias_c[index] = max(self.bias_c[index], measured_c - predicted_c)

    def corrected(self, problem: CellProblem, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The corrected model's cycle time and constraints at x."""
        return self.correct(problem.predict(x))

    def correct(self, pred: Prediction) -> tuple[float, np.ndarray]:
        """The corrected cycle time and constraints of a model's prediction."""
        if not pred.plannable:
            return pred.cycle_time_s + self.bias_t, pred.constraints.copy()
        return pred.cycle_time_s + self.bias_t, self.apply(pred.constraints, pred.joint_ratios)

    def solve(
        self,
        problem: CellProblem,
        x: np.ndarray,
        margin: np.ndarray,
        evaluations: int,
        exact: bool = True,
    ) -> np.ndarray:
        """The corrected model's optimum near x, each constraint ``margin`` inside its limit,
        on the problem's search model, with at most ``evaluations`` predictions (the problem's
        ``search_evaluations`` when it has a cheap model); ``exact``: a point the cheap model put
        inside and the exact one does not is searched again on the exact one.

        COBYLA sees the constraints itself, so from a point the offset says is infeasible it
        returns to the boundary instead of trading a small violation against time, as a
        penalty merit would.
        """
        model = problem.search_model()
        budget = problem.search_evaluations or min(problem.model_start_evaluations, evaluations)
        y = self._search(problem, model, x, margin, budget, rho_begin=0.05)
        if exact and problem.search_evaluations is not None:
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

    def copy(self) -> ModifierAdaptation:
        """An independent modifier with the same offsets, factors and floors."""
        out = ModifierAdaptation(self.scale.size, self.ratio)
        out.restore(self.state())
        return out

    def state(self) -> dict[str, Any]:
        return {
            "t": self.bias_t,
            "c": self.bias_c.tolist(),
            "scale": self.scale.tolist(),
            "floor": self.floor.tolist(),
            "joint_scale": None if self.joint_scale is None else self.joint_scale.tolist(),
            "joint_floor": None if self.joint_floor is None else self.joint_floor.tolist(),
            "n": self.n,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.bias_t, self.n = float(state["t"]), int(state["n"])
        self.bias_c = np.asarray(state["c"], dtype=float)
        self.scale = np.asarray(state["scale"], dtype=float)
        self.floor = np.asarray(state.get("floor", np.ones_like(self.scale)), dtype=float)
        # (absent in checkpoints before per-joint factors: none learnt)
        js, jf = state.get("joint_scale"), state.get("joint_floor")
        self.joint_scale = None if js is None else np.asarray(js, dtype=float)
        self.joint_floor = None if jf is None else np.asarray(jf, dtype=float)
