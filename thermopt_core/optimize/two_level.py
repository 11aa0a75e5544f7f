"""The two-level scheme's problem (report Table 1): one thermal resource per motion.

:class:`TwoLevelResources` maps the resources to spline commands the controller solves
(sub-problem 6). Its model is separable: a cycle's prediction is the sum of each motion's
duration and ∫Γ², ∫q̇² (eq. 1) and each motion's own limits, and each motion depends on its own
resource only. :class:`ResourceTables` tabulates every motion's response on nodes across its
resource bounds, so the model-based start (thousands of evaluations) interpolates instead of
solving N splines per evaluation; the safety screen and every cycle still use the exact
prediction.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..cell import CycleCommand, Task
from ..cell.protocol import MAX_LIMIT_MARGIN, MotionCommand
from ..errors import InvalidInput
from ..profiles import InfeasibleBudgetError, Profile, SplineOptions, spline_optimum
from ..robot import RobotModel
from ..thermal import ThermalModel
from .problems import CellProblem, MotionTerms, Prediction

__all__ = ["TwoLevelResources", "ResourceTables", "MAX_LIMIT_MARGIN"]


# How far below p = 0 a motion's range reaches, in multiples of what the uniform answer cooled it
# (capped at twice the cycle's excess 2E). The full-knowledge ceilings of the hot-nominal generated
# tasks 900/901/903/904 (`benchmarks/gain_ceiling.py --hot-nominal`, session 13) with 2 / 3 / 4:
# 4.200 / 4.200 / 4.200, 11.172 / 11.176 / 11.188, 5.202 / 5.198 / —, 5.798 / 5.754 / 5.754 s; the
# 2E range alone 4.200, 11.188, 5.194, 5.754 s (coarse tables near p = 0 on 901). At 2 two of
# generated_904's three motions sat at their range's lower end.
COOLING_REACH = 3.0


class TwoLevelResources(CellProblem):
    """Report Table 1: one thermal resource p_i per motion, the controller solving sub-problem (6).

    p_i is in seconds of budget **over the motion's own nominal residual at every point**: motion i
    may heat point k by T_k(M_i) ≤ b_k·(d(M_i) + r_ik + p_i), with b_k = T_max,k − γ_k − T_amb,k
    and r_ik = (T_k(M_i⁰) − b_k·d(M_i⁰)) / b_k the residual of the task's own bang-zero-bang motion
    M_i⁰ at point k; i.e. ``resource_ks = (r_i + p_i)·b``. One scalar per motion keeps the
    dimension at N (the report's resources per motion, eq. 5), and the per-point shape of each
    motion's heat is the nominal's: p = 0 is every motion no hotter than its nominal at any
    point (and faster), and the cycle's residual at point k moves by Σ p_i, the report's
    Σ p_i ≤ 0 made relative to the nominal cycle. (The same seconds at every point, absolute,
    would hand a motion that heats J1 the budget of J5 as well, and a cycle bound at J5 would
    then exceed it by what every J1 motion was given: on a generated task every resource
    allocation was screened.)
    """

    name = "two-level"
    search_evaluations = 1500  # the start searches the tabulated model: evaluations are cheap

    def __init__(
        self,
        task: Task,
        planner_robot: RobotModel,
        thermal: ThermalModel,
        knots: int = 30,
        zero_end_acceleration: bool = False,
        limit_margin: float | Sequence[float] = 1e-3,
        confidence: float = 0.95,
        table_nodes: int = 17,
    ) -> None:
        super().__init__(task, planner_robot, thermal, confidence)
        self.knots = knots
        self.zero_end_acceleration = zero_end_acceleration
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._nominal_residuals: np.ndarray | None = None
        self._thermal_offset = np.zeros(thermal.n_points)
        # (m,) the points a negative resource cools: those over T_max in the cycle at p = 0.
        self._cooled = np.zeros(thermal.n_points)
        self._cooling_reference: CycleCommand | None = None
        self.set_limit_margins(limit_margin)
        self.tables = ResourceTables(self, table_nodes)

    @property
    def limit_margins(self) -> np.ndarray:
        """(N,) fraction of each joint's peak torque and velocity motion i's spline keeps free."""
        return self._margins.copy()

    def set_limit_margins(self, margins: float | Sequence[float]) -> None:
        """Per-motion limit margins of the controller's spline (what the planner's model gets
        wrong there: friction, an undeclared part), e.g. learnt from the measured offsets of
        the motions' peak torques; the resource bounds follow."""
        arr = np.broadcast_to(np.asarray(margins, dtype=float), (len(self.motions),)).copy()
        if not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > MAX_LIMIT_MARGIN):
            raise InvalidInput(f"limit_margin: each must be in [0, {MAX_LIMIT_MARGIN}], got {arr.tolist()}")
        # Rounded so that a command (a cache key of the controller) is the same after a JSON trip.
        arr = np.round(arr, 6)
        if getattr(self, "_margins", None) is None or not np.array_equal(arr, self._margins):
            self._margins = arr
            self._bounds = None

    @property
    def thermal_offset(self) -> np.ndarray:
        """(m,) what the cell measured over the model's thermal constraints (measured − predicted,
        in the constraints' units): the range's lower end follows it."""
        return self._thermal_offset.copy()

    def set_thermal_offset(self, offset: Sequence[float] | np.ndarray) -> None:
        """The measured thermal offsets (m,) of the modifier adaptation, e.g. the uniform stage's
        at its nominal repeats: a cycle the model judges inside at p = 0 may measure over T_max."""
        arr = np.round(np.asarray(offset, dtype=float).reshape(self.thermal.n_points), 9)
        if not np.all(np.isfinite(arr)):
            raise InvalidInput(f"thermal_offset: must be finite, got {arr.tolist()}")
        if not np.array_equal(arr, self._thermal_offset):
            self._thermal_offset = arr
            self._bounds = None

    @property
    def cooling_reference(self) -> CycleCommand | None:
        """The cycle measured inside T_max that bounds how far below p = 0 the range reaches."""
        return self._cooling_reference

    def set_cooling_reference(self, command: CycleCommand | None) -> None:
        """A cycle measured inside every limit (the uniform stage's answer). Where the range
        reaches below p = 0, motion i's reach is then :data:`COOLING_REACH` times what that cycle's
        motion i is cooler than its nominal at the cooled points (at most 2E): its allocation lies
        inside the range, and the range is not the tens of seconds 2E makes of a task whose own
        cycle is far over T_max (a review's wrist task: −17.9 s per motion, two-level kept nothing
        of its own)."""
        if command != self._cooling_reference:
            self._cooling_reference = command
            self._bounds = None

    def _cooling_reach(self, excess: float) -> np.ndarray:
        """(N,) how far below its lower end each motion's range reaches (s of budget): 2E, or
        :data:`COOLING_REACH` times what the cooling reference (a cycle measured inside: the uniform
        answer) cooled the motion at the cooled points, if less."""
        reach = np.full(len(self.motions), 2.0 * excess)
        if self._cooling_reference is None:
            return reach
        cooled = self._cooled > 0
        try:
            profiles = self.command_profiles(self._cooling_reference)
        except InfeasibleBudgetError:
            return reach
        for k, profile in enumerate(profiles):
            shift = float(np.max((self._residuals_s(profile) - self.nominal_residuals[k])[cooled]))
            reach[k] = min(reach[k], max(-COOLING_REACH * shift, 1e-3))
        return reach

    def _models_changed(self) -> None:
        super()._models_changed()
        self._bounds = None
        self._nominal_residuals = None
        self.tables.clear()

    @property
    def labels(self) -> list[str]:
        return [f"{m.label}.p_s" for m in self.motions]

    def _residuals_s(self, profile: Profile) -> np.ndarray:
        """(m,) per point (T_k(M) − b_k d(M)) / b_k of a profile, in seconds of budget (a 0.1 ms
        grid: a bang-zero-bang motion's heat is then within ~1e-5 relative, 2.5e-4 at 2 ms, and p
        = 0 must give the spline no more than the nominal's own heat)."""
        heat = profile.heat(self.thermal, dt=1e-4)
        return (heat - self.thermal.budget_rate * profile.duration) / self.thermal.budget_rate

    @property
    def nominal_residuals(self) -> np.ndarray:
        """(N, m) r_ik: each motion's own bang-zero-bang residual at every point (s of budget)."""
        if self._nominal_residuals is None:
            self._nominal_residuals = np.array(
                [
                    self._residuals_s(
                        self.planner.prepare(
                            m, MotionCommand(generator="bzb", descriptor=m.motion.descriptor)
                        ),
                    )
                    for m in self.motions
                ]
            )
        return self._nominal_residuals

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """From 0, the nominal motion's residual at every point (or the lowest shift the spline can
        meet under its margin, :meth:`_lowest_plannable`; below 0 where that cycle is over T_max,
        :meth:`_extend_below_nominal`), to the shift at which the limit-bound fastest spline
        (:meth:`_fastest`, which may lower a margin no spline can keep) is inside at every point."""
        if self._bounds is None:
            lo, hi = [], []
            for k in range(len(self.motions)):
                fastest = self._fastest(k)
                p_hi = float(np.max(self._residuals_s(fastest) - self.nominal_residuals[k]))
                # (a faster motion that heats no point more than the nominal: a sliver of range)
                p_hi = max(p_hi, 1e-3)
                p_lo = self._lowest_plannable(k, 0.0, p_hi)
                lo.append(p_lo)
                # (a motion plannable only at the fastest: a sliver above it, where more budget
                # changes nothing, so that the bounds stay a range)
                hi.append(max(p_hi, p_lo + 1e-3))
            self._bounds = (np.array(lo), np.array(hi))
            self._extend_below_nominal()
        return self._bounds

    def _extend_below_nominal(self) -> None:
        """Where the cycle of every motion as hot as its nominal is already over T_max (a tight
        T_max, a hot PLC wait), the range reaches below p = 0 — motions cooler than their nominal —
        by twice that cycle's excess E = max_k c_k·t_c (s of budget: the resources sum into the
        cycle's residual), or less where a cycle measured inside bounds it (:meth:`_cooling_reach`),
        down to what each spline can still meet. Without it every command of the
        range was over T_max: a review's two-level stage was refused throughout and only the
        uniform answer stood. A cycle inside at p = 0 keeps the range [0, …] (and its tables)."""
        lo, hi = self._bounds
        self._cooled = np.zeros(self.thermal.n_points)
        pred = self.predict(lo)
        if not pred.plannable:
            return
        m = self.thermal.n_points
        over = pred.constraints[:m] + self._thermal_offset
        excess = float(np.max(over)) * pred.cycle_time_s
        if not excess > 0:
            return
        # A negative resource lowers the motion's budget at the cycle's points over T_max only: the
        # same seconds at every point would make a point the motion hardly heats (its residual ≈
        # −d) demand d ≥ d⁰ + |p| — every motion slower by |p| (on a generated 2-motion task every
        # two-level point was slower than the uniform answer).
        self._cooled = (over > 0).astype(float)
        reach = self._cooling_reach(excess)
        new = np.array([self._lowest_plannable(k, lo[k] - reach[k], lo[k]) for k in range(len(lo))])
        self._bounds = (new, np.maximum(hi, new + 1e-3))

    def _plannable(self, k: int, p: float) -> bool:
        try:
            self.planner.prepare(self.motions[k], self.motion_command(k, p))
        except InfeasibleBudgetError:
            return False
        return True

    def _lowest_plannable(self, k: int, lo: float, hi: float, iterations: int = 12) -> float:
        """The smallest resource in [lo, hi] motion k's spline can meet under its margin: lo
        unless a large margin (slow, low-torque splines) makes the nominal's heat unreachable;
        then bisection to 1/4096 of the range towards hi (the fastest spline: plannable)."""
        if self._plannable(k, lo) or not self._plannable(k, hi):
            # (Nothing plannable at all: the bounds stand, and every command is screened.)
            return lo
        a, b = lo, hi
        for _ in range(iterations):
            mid = 0.5 * (a + b)
            a, b = (a, mid) if self._plannable(k, mid) else (mid, b)
        return b

    def _fastest(self, k: int) -> Profile:
        """Motion k's limit-bound spline under its margin. A margin no duration can keep (the
        gravity torque alone above what it leaves) is lowered in steps of 0.05 until one can:
        the commands near the limits are then the safety screen's to refuse."""
        m = self.motions[k]
        while True:
            try:
                return spline_optimum(
                    self.planner.robot_for(m),
                    m.path,
                    None,
                    # at the commands' knots, as the controller runs them (cell/controller.py)
                    options=SplineOptions(limit_margin=float(self._margins[k]), limit_bound_knots=0),
                ).profile
            except InfeasibleBudgetError as exc:
                if self._margins[k] <= 1e-3:
                    mass = self.planner.robot_for(m).payload.mass
                    raise InfeasibleBudgetError(
                        f"{m.label}: no spline of this motion stays inside the limits carrying "
                        f"{mass:g} kg ({exc}); the two-level scheme cannot plan the task"
                    ) from None
                self._margins[k] = max(1e-3, round(float(self._margins[k]) - 0.05, 6))

    def safe_command(self) -> CycleCommand:
        """The lower bounds: every motion no hotter per point than its nominal bang-zero-bang, and
        faster (the spline optimum for the nominal's own heat) — or cooler, where that cycle is
        over T_max (:meth:`_extend_below_nominal`)."""
        return self.command(self.bounds()[0])

    def safe_point(self) -> np.ndarray:
        return self.bounds()[0].copy()

    def nominal(self) -> np.ndarray:
        """Every motion alone at T_max at its binding point (p_i = −max_k r_ik) where its nominal
        is cooler than that, else as hot as its nominal (p_i = 0); inside the bounds."""
        lo, hi = self.bounds()
        alone = np.maximum(0.0, -np.max(self.nominal_residuals, axis=1))
        return np.clip(alone, lo, hi)

    def motion_command(self, k: int, p: float) -> MotionCommand:
        """Motion k's spline command for resource p (s of budget over its nominal residual at every
        point; a negative p at the points :meth:`_extend_below_nominal` cools only) under its limit
        margin."""
        shift = p if p >= 0 else p * self._cooled
        resource = (self.nominal_residuals[k] + shift) * self.thermal.budget_rate
        return MotionCommand(
            generator="spline",
            resource_ks=tuple(float(r) for r in resource),
            knots=self.knots,
            zero_end_acceleration=self.zero_end_acceleration,
            limit_margin=float(self._margins[k]),
            payload_kg=self.payload_of(k),
        )

    def command(self, x: np.ndarray) -> CycleCommand:
        lo, hi = self.bounds()
        x = np.clip(np.asarray(x, dtype=float), lo, hi)
        return CycleCommand(motions=tuple(self.motion_command(k, float(p)) for k, p in enumerate(x)))

    # command_profiles raises InfeasibleBudgetError for resources no spline duration meets (an
    # over-declared part can make even the lower bound unreachable under the learnt margins):
    # predict_command then says the command is not plannable, and the run never executes it.

    def search_model(self) -> Callable[[np.ndarray], Prediction]:
        """The tabulated model (:class:`ResourceTables`): exact at its nodes, linear between."""
        return self.tables.predict


class ResourceTables:
    """Every motion's :class:`MotionTerms` at ``nodes`` resources across its bounds.

    Nodes are Chebyshev–Lobatto points of [lo_i, hi_i] (denser at the ends), plus midpoints
    where a limit turns binding between two nodes (:attr:`limit_tol`). A motion's table is
    rebuilt when its limit margin or bounds change. A node whose spline cannot be planned makes
    the intervals beside it unplannable.
    """

    limit_tol = 0.02  # largest error of an interpolated limit ratio an interval may keep

    def __init__(self, problem: TwoLevelResources, nodes: int = 17) -> None:
        if nodes < 2:
            raise InvalidInput(f"table_nodes: need at least 2, got {nodes}")
        self.problem = problem
        self.nodes = nodes
        self._tables: dict[int, tuple[tuple[float, float, float], np.ndarray, list[MotionTerms | None]]] = {}

    def clear(self) -> None:
        """Forget every table (the planner's models changed)."""
        self._tables.clear()

    def _table(self, k: int) -> tuple[np.ndarray, list[MotionTerms | None]]:
        problem = self.problem
        lo, hi = problem.bounds()
        key = (float(problem.limit_margins[k]), float(lo[k]), float(hi[k]), problem._cooled.tobytes())
        cached = self._tables.get(k)
        if cached is not None and cached[0] == key:
            return cached[1], cached[2]
        u = 0.5 * (1.0 - np.cos(np.pi * np.arange(self.nodes) / (self.nodes - 1)))
        ps = list(lo[k] + (hi[k] - lo[k]) * u)
        terms = [self._node(k, float(p)) for p in ps]
        # A limit reached between two nodes is a kink the linear interpolant cuts (10 % of a
        # limit on a generated motion): halve such intervals, checking the midpoint's exact
        # terms against the interpolant, up to as many extra nodes again.
        width = 1e-3 * (hi[k] - lo[k])
        extra = 0
        j = 0
        while j < len(ps) - 1 and extra < self.nodes:
            a, b = terms[j], terms[j + 1]
            if a is None or b is None or ps[j + 1] - ps[j] <= width:
                j += 1
                continue
            mid = 0.5 * (ps[j] + ps[j + 1])
            t = self._node(k, mid)
            if t is not None and np.max(np.abs(0.5 * (a.limits + b.limits) - t.limits)) <= self.limit_tol:
                j += 1
                continue
            ps.insert(j + 1, mid)
            terms.insert(j + 1, t)
            extra += 1
        grid = np.array(ps)
        self._tables[k] = (key, grid, terms)
        return grid, terms

    def _node(self, k: int, p: float) -> MotionTerms | None:
        problem = self.problem
        try:
            profile = problem.planner.prepare(problem.motions[k], problem.motion_command(k, p))
        except InfeasibleBudgetError:
            return None
        return problem.motion_terms(k, profile)

    def terms(self, k: int, p: float) -> MotionTerms | None:
        """Motion k's terms at resource p (clipped to its bounds), linear between nodes; None if
        a node beside p cannot be planned."""
        ps, terms = self._table(k)
        p = float(np.clip(p, ps[0], ps[-1]))
        j = int(np.clip(np.searchsorted(ps, p, side="right") - 1, 0, len(ps) - 2))
        a, b = terms[j], terms[j + 1]
        if a is None or b is None:
            return None
        w = (p - ps[j]) / (ps[j + 1] - ps[j]) if ps[j + 1] > ps[j] else 0.0
        return MotionTerms(
            (1 - w) * a.duration_s + w * b.duration_s,
            (1 - w) * a.sq_torque + w * b.sq_torque,
            (1 - w) * a.sq_velocity + w * b.sq_velocity,
            (1 - w) * a.limits + w * b.limits,
            None
            if a.joint_ratios is None or b.joint_ratios is None
            else (1 - w) * a.joint_ratios + w * b.joint_ratios,
            None
            if a.abs_velocity is None or b.abs_velocity is None
            else (1 - w) * a.abs_velocity + w * b.abs_velocity,
        )

    def predict(self, x: np.ndarray) -> Prediction:
        """The cycle's prediction for resources x ((N,), s) from the tables."""
        terms = [self.terms(k, float(p)) for k, p in enumerate(np.asarray(x, dtype=float))]
        if any(t is None for t in terms):
            return self.problem.unplannable()
        return self.problem.assemble(terms)  # type: ignore[arg-type]
