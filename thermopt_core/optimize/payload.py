"""The parts a task declares wrong, identified from the controller's torque samples.

A part is a point mass at its declared offset beyond the flange, so the rigid-body torques are
affine in its mass (report eq. 23 is linear in the inertial parameters). On every sample of the
task's own cycle, motion or hold, the measured torque minus the planner's model is

    Γ_meas − Γ_model = Σ_p Δm_p · ∂Γ/∂m_p(q, q̇, q̈) + ΔF_v ∘ q̇ + ΔF_s ∘ sign(q̇) + noise,

with ∂Γ/∂m_p the torque of 1 kg of part p (RNEA with and without it: friction cancels) and the
friction errors ΔF_v, ΔF_s (per joint) as nuisance parameters: the true friction is off the
catalogue too, and left out it would be read as payload. q, q̇, q̈ are the controller's own
commanded samples (it knows the profile it ran), Γ_meas its torque samples. Weighted least
squares, each joint weighted by its own residual variance (iterated), gives every Δm_p with its
standard error. Why a mass and not a factor on the torque: a factor learnt at one speed
understates the next (an under-declared part's share of the torque grows with the
acceleration); the mass is right at every speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cell import CycleMeasurement, MotionPlanner, Task
from ..cell.task import MAX_PART_KG, Gripper, ResolvedMotion
from ..profiles import Profile

__all__ = ["PartPayload", "PayloadIdentification", "ADOPT_SIGMAS", "ADOPT_MIN_KG"]

# A part's identified mass replaces its declaration only when the difference is beyond this many
# standard errors (a correctly declared part on an arm that matches its model then keeps its
# declaration, bit for bit; σ counts the sensor noise only) ...
ADOPT_SIGMAS = 4.0
# ... and beyond this many kg: below it, a torque changes by less than the sensor noise on the
# Rx90's wrist (0.1 kg at 0.1 m is 0.1 N·m against a 0.5 % σ of its peak).
ADOPT_MIN_KG = 0.1
_IRLS_ROUNDS = 4


@dataclass(frozen=True)
class PartPayload:
    """One part of the task: the grip that takes it (cycle index, label), its declared mass and
    the identified one with its standard error (kg; None before any sample), and whether the
    planner uses the identified mass (:data:`ADOPT_SIGMAS`, :data:`ADOPT_MIN_KG`)."""

    grip_index: int
    label: str
    declared_kg: float
    identified_kg: float | None
    sigma_kg: float | None
    adopted: bool
    samples: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class PayloadIdentification:
    """Normal equations of the payload regression, accumulated over measured cycles.

    ``planner`` gives the robot models (its base robot with the declared part, 1 kg or none);
    ``motions`` are the task's resolved motions (their paths and parts). Add the task's own cycles
    with :meth:`add`; :meth:`parts` and :meth:`adopted` read the estimate.
    """

    def __init__(self, task: Task, planner: MotionPlanner, motions: Sequence[ResolvedMotion]) -> None:
        self.task = task
        self.planner = planner
        self.motions = list(motions)
        self.grips = [i for i, s in enumerate(task.cycle) if isinstance(s, Gripper) and s.action == "grip"]
        self._col = {g: c for c, g in enumerate(self.grips)}
        self.n_joints = planner.robot.n_joints
        p = self.n_parameters
        self._a = np.zeros((self.n_joints, p, p))  # per joint Σ x xᵀ
        self._b = np.zeros((self.n_joints, p))  # per joint Σ x y
        self._c = np.zeros(self.n_joints)  # per joint Σ y²
        self._n = np.zeros(self.n_joints)  # per joint sample count
        self._part_samples = np.zeros(len(self.grips))
        self._holds = {h.cycle_index: h for h in task.holds()}

    @property
    def n_parameters(self) -> int:
        """Δm per part, then ΔF_v and ΔF_s per joint."""
        return len(self.grips) + 2 * self.n_joints

    # ----- accumulation ------------------------------------------------------------------
    def add(self, m: CycleMeasurement, profiles: Sequence[Profile]) -> None:
        """One measured cycle and the profile the controller ran for each of its motions (in
        cycle order, on the measurement's time grid ``m.t``): every motion window, and every hold
        whose segment record lines up with the task's cycle."""
        t = np.asarray(m.t, dtype=float)
        aligned = len(m.segments) == len(self.task.cycle)
        for i_seg, seg in enumerate(m.segments):
            i0, i1 = int(np.searchsorted(t, seg.start_s - 1e-9)), int(np.searchsorted(t, seg.end_s - 1e-9))
            if i1 <= i0:
                continue
            if seg.kind == "motion" and seg.motion_index is not None:
                k = seg.motion_index
                motion, profile = self.motions[k], profiles[k]
                s = profile.sample(np.clip(t[i0:i1] - seg.start_s, 0.0, profile.duration))
                self._add_rows(
                    motion.grip_index,
                    motion.declared_payload_kg,
                    motion.payload_com_m,
                    s.q,
                    s.qd,
                    s.qdd,
                    m.torque[i0:i1],
                )
            elif aligned and i_seg in self._holds:
                h = self._holds[i_seg]
                q = np.tile(h.q, (i1 - i0, 1))
                zeros = np.zeros_like(q)
                self._add_rows(
                    h.grip_index, h.declared_payload_kg, h.payload_com_m, q, zeros, zeros, m.torque[i0:i1]
                )

    def _add_rows(
        self,
        grip: int | None,
        declared_kg: float,
        com_m: float,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        torque: np.ndarray,
    ) -> None:
        """Samples (S, n) of one window carrying the part of ``grip`` (None: none)."""
        robot = self.planner.robot_for_payload(declared_kg, com_m)
        y = np.asarray(torque, dtype=float) - robot.inverse_dynamics(q, qd, qdd)
        n, p, parts = self.n_joints, self.n_parameters, len(self.grips)
        unit = None
        if grip is not None and grip in self._col:
            one = self.planner.robot_for_payload(1.0, com_m).rnea(q, qd, qdd)
            unit = one - self.planner.robot_for_payload(0.0, com_m).rnea(q, qd, qdd)
            self._part_samples[self._col[grip]] += q.shape[0]
        for j in range(n):
            x = np.zeros((q.shape[0], p))
            if unit is not None:
                x[:, self._col[grip]] = unit[:, j]
            x[:, parts + j] = qd[:, j]
            x[:, parts + n + j] = np.sign(qd[:, j])
            self._a[j] += x.T @ x
            self._b[j] += x.T @ y[:, j]
            self._c[j] += float(y[:, j] @ y[:, j])
            self._n[j] += q.shape[0]

    # ----- the estimate ------------------------------------------------------------------
    def solve(self) -> tuple[np.ndarray, np.ndarray]:
        """θ (n_parameters,) and its covariance, by iteratively reweighted least squares: each
        joint's rows weighted by 1/σ_j², σ_j² its residual variance (start: 1/Σy² per sample)."""
        p = self.n_parameters
        if not np.any(self._n):
            return np.zeros(p), np.full((p, p), np.nan)
        w = self._n / np.maximum(self._c, 1e-300)
        theta = np.zeros(p)
        cov = np.full((p, p), np.nan)
        for _ in range(_IRLS_ROUNDS):
            a = np.tensordot(w, self._a, axes=1)
            b = w @ self._b
            # Parameters the cycle never excites (a joint that never moves) stay at zero.
            active = np.diag(a) > 1e-12 * max(float(np.max(np.diag(a))), 1e-300)
            theta = np.zeros(p)
            cov = np.full((p, p), np.nan)
            sub = np.ix_(active, active)
            # Unit diagonal first: the joints' weights may differ by many decades (a joint fitted
            # exactly), and a pseudo-inverse must not read that as rank loss.
            d = 1.0 / np.sqrt(np.diag(a)[active])
            inv = (
                d[:, None]
                * np.linalg.pinv(d[:, None] * a[sub] * d[None, :], rcond=1e-12, hermitian=True)
                * d[None, :]
            )
            theta[active] = inv @ b[active]
            cov[sub] = inv
            rss = self._c - 2.0 * self._b @ theta + np.einsum("i,jik,k->j", theta, self._a, theta)
            dof = np.maximum(self._n - 1.0, 1.0)
            # (a variance floor far below any sensor's: an exact fit keeps a finite weight)
            var = np.maximum(rss / dof, 1e-12 * self._c / np.maximum(self._n, 1.0) + 1e-30)
            w = np.where(self._n > 0, 1.0 / var, 0.0)
        return theta, cov

    def parts(self) -> list[PartPayload]:
        """Every part of the task with its declared and identified mass (:class:`PartPayload`)."""
        theta, cov = self.solve()
        out = []
        for c, g in enumerate(self.grips):
            seg = self.task.cycle[g]
            declared = seg.declared_kg
            n = int(self._part_samples[c])
            var = float(cov[c, c]) if n else float("nan")
            if n == 0 or not np.isfinite(var):
                out.append(PartPayload(g, seg.name or f"cycle[{g}]", float(declared), None, None, False, n))
                continue
            dm, sigma = float(theta[c]), float(np.sqrt(max(var, 0.0)))
            mass = float(np.clip(declared + dm, 0.0, MAX_PART_KG))
            adopted = abs(dm) > max(ADOPT_SIGMAS * sigma, ADOPT_MIN_KG)
            out.append(PartPayload(g, seg.name or f"cycle[{g}]", float(declared), mass, sigma, adopted, n))
        return out

    def adopted(self) -> dict[int, float]:
        """{grip cycle index: identified kg} of the parts whose identified mass replaces the
        declaration."""
        return {p.grip_index: float(p.identified_kg) for p in self.parts() if p.adopted}

    # ----- checkpoints -------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "a": self._a.tolist(),
            "b": self._b.tolist(),
            "c": self._c.tolist(),
            "n": self._n.tolist(),
            "part_samples": self._part_samples.tolist(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        a = np.asarray(state["a"], dtype=float)
        if a.shape != self._a.shape:
            raise ValueError(f"payloads: state of {a.shape} for a task needing {self._a.shape}")
        self._a = a
        self._b = np.asarray(state["b"], dtype=float)
        self._c = np.asarray(state["c"], dtype=float)
        self._n = np.asarray(state["n"], dtype=float)
        self._part_samples = np.asarray(state["part_samples"], dtype=float)
