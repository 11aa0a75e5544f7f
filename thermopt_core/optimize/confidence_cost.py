"""What a run's confidence costs in cycle time (issue 14: "the cost of the 95 % confidence against
the point estimate stated per task").

The thermal constraint holds the identified model's upper bound at the run's confidence c under
T_max (eq. 7 on the band). The same corrected model (:mod:`.modifier`, anchored at the answer)
is searched from the answer three times, its thermal rows at three levels:

- c itself, the stated confidence;
- 0.5, the band's centre: eq. 1 corrected by its discrepancy term's bias, without the band's width;
- 0, eq. 1's point estimate (the report's constraint).

Each level's expected cycle is the corrected model's optimum near the answer, searched the way the
model-based start searches (the same solver, the same evaluations), every limit at its boundary
(no noise allowance, so the three are alike). Their ratios split the cost: the band's width
(c against 0.5) and what eq. 1's own bias costs (0.5 against 0). Both are model figures: the
measured cost needs a second run at the other confidence (review 20 measured +12.8 % by running
twice on a hot J1 shuttle, +1.6 % of it the band). A level whose search ends outside a limit of
the corrected model is not stated (``None``).

The modifier's thermal offsets were learnt at c (measured − predicted rows). At another level κ
they are moved by what the answer's measured cycle reads at κ against at c, less the same
difference in the model's prediction there, so the corrected model at κ reproduces the answer's
measured κ-rows exactly (:meth:`~.problems.CellProblem.measured_thermal_rows`, kept with the
candidate).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from .modifier import ModifierAdaptation
from .problems import CellProblem

__all__ = ["ConfidenceCost", "CENTRE", "POINT_ESTIMATE", "LEVELS", "confidence_cost"]

CENTRE = 0.5  # the band's median: the bias-corrected centre
POINT_ESTIMATE = 0.0  # eq. 1 as the report identifies it
LEVELS = (CENTRE, POINT_ESTIMATE)  # the levels beside the run's own confidence


@dataclass(frozen=True)
class ConfidenceCost:
    """The corrected model's expected cycle time (s) at the stated confidence, at the band's centre
    and at eq. 1's point estimate, each searched from the answer; ``None`` where that search found
    no point inside every limit of the corrected model."""

    confidence: float
    at_confidence_s: float
    at_centre_s: float | None
    at_point_estimate_s: float | None
    # The point estimate's settings are not safe ones: by how many K the corrected model's band
    # centre (the expected stabilised temperature) puts them over T_max at the hottest point
    # (review 21: the confidence-0 runs ended 0.3–2.6 K over T_max in truth on 17 of 21 tasks).
    point_estimate_over_k: float | None = None

    @staticmethod
    def _ratio(a: float | None, b: float | None) -> float | None:
        return None if a is None or b is None or not b > 0 else a / b - 1.0

    @property
    def cost(self) -> float | None:
        """t_c at the confidence / t_c at the point estimate − 1 (positive: the confidence costs time)."""
        return self._ratio(self.at_confidence_s, self.at_point_estimate_s)

    @property
    def band_cost(self) -> float | None:
        """What the band's width costs: t_c at the confidence / t_c at the centre − 1."""
        return self._ratio(self.at_confidence_s, self.at_centre_s)

    @property
    def bias_cost(self) -> float | None:
        """What correcting eq. 1's bias costs: t_c at the centre / t_c at the point estimate − 1."""
        return self._ratio(self.at_centre_s, self.at_point_estimate_s)

    def to_dict(self) -> dict[str, Any]:
        return {
            "confidence": self.confidence,
            "at_confidence_s": self.at_confidence_s,
            "at_centre_s": self.at_centre_s,
            "at_point_estimate_s": self.at_point_estimate_s,
            "cost": self.cost,
            "band_cost": self.band_cost,
            "bias_cost": self.bias_cost,
            "point_estimate_over_k": self.point_estimate_over_k,
            "basis": "corrected model, searched from the answer at each level",
        }


@contextmanager
def _at_level(problem: CellProblem, level: float) -> Iterator[CellProblem]:
    """``problem`` with its thermal rows at ``level`` for the block (the problem itself, not a
    copy: a two-level problem's tables assemble their predictions through it)."""
    kept = problem.confidence
    problem.confidence = float(level)
    try:
        yield problem
    finally:
        problem.confidence = kept


def _level_modifier(
    problem: CellProblem,
    modifier: ModifierAdaptation,
    x: np.ndarray,
    level: float,
    measured_rows: dict[str, list[float]] | None,
    measured_at_confidence: np.ndarray | None,
) -> ModifierAdaptation:
    """The modifier for thermal rows at ``level``: its thermal offsets moved by the answer's
    measured rows at ``level`` − at c, less the model's same difference at x."""
    out = modifier.copy()
    th = problem.thermal_slice
    row = None if measured_rows is None else measured_rows.get(str(level))
    if row is None or measured_at_confidence is None:
        return out  # (the model's difference stands for the measured one)
    model = problem.search_model()
    pred_c = model(x).constraints[th]
    with _at_level(problem, level):
        pred_level = model(x).constraints[th]
    out.bias_c = out.bias_c.copy()
    out.bias_c[th] += (np.asarray(row) - measured_at_confidence) - (pred_level - pred_c)
    return out


def _searched_cycle(
    problem: CellProblem, modifier: ModifierAdaptation, x: np.ndarray, evaluations: int
) -> tuple[float | None, np.ndarray]:
    """The corrected model's optimum y near x with every limit at its boundary: its expected cycle
    time (s), or ``None`` if the search ends outside a limit, and y. On the problem's search
    model alone (a two-level problem's interpolated tables: the same model at every level, and no
    spline solved)."""
    zero = np.zeros(problem.n_constraints)
    y = modifier.solve(problem, x, zero, evaluations, exact=False)
    pred = problem.search_model()(y)
    if not pred.plannable:
        return None, y
    f, c = modifier.correct(pred)
    if float(np.max(c)) > 1e-9:
        return None, y
    return float(f), y


def _over_t_max_k(problem: CellProblem, modifier: ModifierAdaptation, y: np.ndarray) -> float:
    """max over the points of the corrected model's stabilised temperature − T_max (K) at y, its
    thermal rows at the problem's present level."""
    _, c = modifier.correct(problem.search_model()(y))
    return float(np.max(c[problem.thermal_slice] * problem.thermal.budget_rate))


def confidence_cost(
    problem: CellProblem,
    modifier: ModifierAdaptation,
    x: np.ndarray,
    measured_rows: dict[str, list[float]] | None = None,
    measured_at_confidence: np.ndarray | None = None,
    evaluations: int | None = None,
) -> ConfidenceCost | None:
    """What ``problem``'s confidence costs at the answer x (:class:`ConfidenceCost`), with the
    ``modifier`` anchored there; ``measured_rows`` (``CellProblem.measured_thermal_rows`` at
    :data:`LEVELS`) and
    ``measured_at_confidence`` ((m,), the answer's measured thermal rows at c) place each level's
    thermal offsets. ``None`` when the confidence is 0 or the model carries no band (nothing to
    cost), or when no point near x is inside every limit at the confidence itself."""
    if problem.confidence == 0 or not getattr(problem.thermal, "has_uncertainty", False):
        return None
    x = np.asarray(x, dtype=float)
    # (the start's refinement budget: on a 12-motion bzb answer 30·n + 60 moved the figures by
    # 0.02 % in 2.4× the time, 184 s against 78 s; 40 s since predictions sample a motion once)
    budget = evaluations if evaluations is not None else 10 * x.size + 20
    at_c, _ = _searched_cycle(problem, modifier, x, budget)
    if at_c is None:
        return None
    levels: dict[float, tuple[float | None, np.ndarray]] = {}
    modifiers = {}
    for level in LEVELS:
        modifiers[level] = _level_modifier(problem, modifier, x, level, measured_rows, measured_at_confidence)
        with _at_level(problem, level):
            levels[level] = _searched_cycle(problem, modifiers[level], x, budget)
    over = None
    if levels[POINT_ESTIMATE][0] is not None:
        with _at_level(problem, CENTRE):
            over = _over_t_max_k(problem, modifiers[CENTRE], levels[POINT_ESTIMATE][1])
    return ConfidenceCost(
        problem.confidence, at_c, levels[CENTRE][0], levels[POINT_ESTIMATE][0], point_estimate_over_k=over
    )
