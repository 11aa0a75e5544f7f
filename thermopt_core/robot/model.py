"""The rigid-body model of the robot, loaded from its URDF with Pinocchio.

Arrays of samples are ``(N, 6)``: one row per sample, one column per joint, joint space,
SI units (rad, rad/s, rad/s², N·m). The world frame has z up, gravity −9.81 m/s² along z.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InvalidInput, ThermoptError
from .parameters import Payload
from .urdf import DEFAULT_URDF, JOINT_NAMES, read_actuators

__all__ = ["RobotModel", "JointLimitError", "FLAT_CONFIGURATION"]

# The report's Figure 7: arm stretched horizontally (upper arm and forearm along x0), in the
# controller's joint convention where q = 0 is the arm vertical.
FLAT_CONFIGURATION = np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0])
FLAT_CONFIGURATION.setflags(write=False)


class JointLimitError(ThermoptError, ValueError):
    """A configuration or path leaves a joint's range; the message names the joint."""


@dataclass(frozen=True)
class _Limits:
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    peak_torque: np.ndarray


class RobotModel:
    """A fixed-base serial robot: Pinocchio model plus friction, actuators and a flange payload.

    Build with :meth:`load`. The object is immutable in use: :meth:`with_payload` and
    :meth:`with_friction` return new models (the cell's "true" robot and the planner's
    model are two instances).
    """

    def __init__(
        self,
        model: pin.Model,
        urdf_path: Path,
        gear_ratio: np.ndarray,
        rated_torque: np.ndarray,
        payload: Payload,
        bare_flange_inertia: pin.Inertia,
    ) -> None:
        self.model = model
        self.urdf_path = urdf_path
        self.gear_ratio = gear_ratio
        self.rated_torque = rated_torque
        self.payload = payload
        self._bare_flange_inertia = bare_flange_inertia
        self._data = model.createData()
        self._pool = pin.ModelPool(model, 1)
        self.flange_frame = model.getFrameId("flange")

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def load(cls, urdf_path: Path | str = DEFAULT_URDF, payload: Payload | None = None) -> RobotModel:
        """Load a URDF: kinematics, inertias, limits, friction (``<dynamics>``), actuators."""
        urdf_path = Path(urdf_path)
        text = urdf_path.read_text()
        model = pin.buildModelFromXML(text)
        if model.nq != model.nv:
            raise InvalidInput(f"{urdf_path}: only revolute/prismatic joints are supported")
        actuators = read_actuators(text)
        names = [model.names[i] for i in range(1, model.njoints)]
        gear = np.array([actuators[n].gear_ratio if n in actuators else 1.0 for n in names])
        rated = np.array([actuators[n].rated_torque if n in actuators else np.nan for n in names])
        armature = np.array([actuators[n].armature if n in actuators else 0.0 for n in names])
        model.armature[:] = armature
        bare = pin.Inertia(model.inertias[model.njoints - 1])
        robot = cls(model, urdf_path, gear, rated, Payload(), bare)
        return robot.with_payload(payload) if payload is not None else robot

    def with_payload(self, payload: Payload) -> RobotModel:
        """The same robot carrying ``payload`` (flange frame), replacing any previous payload."""
        model = self.model.copy()
        last = model.njoints - 1
        flange = model.frames[self.flange_frame].placement  # in the last joint's frame
        inertia = pin.Inertia(
            payload.mass, np.asarray(payload.com, dtype=float), np.asarray(payload.inertia, dtype=float)
        )
        model.inertias[last] = self._bare_flange_inertia + flange.act(inertia)
        return RobotModel(
            model, self.urdf_path, self.gear_ratio, self.rated_torque, payload, self._bare_flange_inertia
        )

    def with_friction(self, viscous: np.ndarray, coulomb: np.ndarray) -> RobotModel:
        """The same robot with other friction coefficients (per joint, N·m·s/rad and N·m; each
        finite and ≥ 0: friction opposes the motion)."""
        model = self.model.copy()
        pairs = (("viscous", viscous, model.damping), ("coulomb", coulomb, model.friction))
        for name, value, target in pairs:
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise InvalidInput(f"{name}: numbers, one per joint, got {value!r}") from None
            if arr.shape != target.shape:
                raise InvalidInput(f"{name}: {target.size} values (one per joint), got shape {arr.shape}")
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise InvalidInput(
                    f"{name}: finite values ≥ 0 (friction opposes the motion), got {arr.tolist()}"
                )
            target[:] = arr
        return RobotModel(
            model, self.urdf_path, self.gear_ratio, self.rated_torque, self.payload, self._bare_flange_inertia
        )

    # ----- properties ---------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.model.nv

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.model.names[i] for i in range(1, self.model.njoints))

    @property
    def lower(self) -> np.ndarray:
        """Lower joint positions (rad), shape (6,)."""
        return self.model.lowerPositionLimit.copy()

    @property
    def upper(self) -> np.ndarray:
        """Upper joint positions (rad), shape (6,)."""
        return self.model.upperPositionLimit.copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        """Maximum joint speeds (rad/s), shape (6,)."""
        return self.model.velocityLimit.copy()

    @property
    def peak_torque(self) -> np.ndarray:
        """Peak joint torques (N·m), shape (6,)."""
        return self.model.effortLimit.copy()

    @property
    def viscous(self) -> np.ndarray:
        """Viscous friction F_v (N·m·s/rad), shape (6,)."""
        return self.model.damping.copy()

    @property
    def coulomb(self) -> np.ndarray:
        """Coulomb friction F_s (N·m), shape (6,)."""
        return self.model.friction.copy()

    @property
    def armature(self) -> np.ndarray:
        """Rotor inertia reflected on the joint side N²·J_m (kg·m²), shape (6,)."""
        return self.model.armature.copy()

    # ----- checks -------------------------------------------------------------------------
    def check_configuration(self, q: np.ndarray, what: str = "configuration") -> None:
        """Raise :class:`JointLimitError` naming the first joint of ``q`` (6,) or (N, 6) out of range."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[-1] != self.n_joints:
            raise InvalidInput(f"{what}: expected {self.n_joints} joint values, got {q.shape[-1]}")
        if not np.all(np.isfinite(q)):
            raise InvalidInput(f"{what}: joint values must be finite")
        tol = 1e-9
        for j, name in enumerate(self.joint_names):
            lo, hi = self.model.lowerPositionLimit[j], self.model.upperPositionLimit[j]
            qmin, qmax = q[:, j].min(), q[:, j].max()
            if qmin < lo - tol or qmax > hi + tol:
                bad = qmin if qmin < lo - tol else qmax
                # (the excess stated on its own: at 4 decimals a pose 0.001° over reads as the limit)
                excess = (lo - bad) if bad < lo else (bad - hi)
                raise JointLimitError(
                    f"{what}: {name} reaches {bad:.4f} rad ({np.degrees(bad):.1f}°), "
                    f"{excess:.3g} rad ({np.degrees(excess):.3g}°) outside its range "
                    f"[{lo:.4f}, {hi:.4f}] rad ([{np.degrees(lo):.1f}°, {np.degrees(hi):.1f}°])"
                )

    # ----- dynamics -----------------------------------------------------------------------
    def rnea(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Rigid-body torques M(q)q̈ + N(q,q̇)q̇ + G(q) (armature included), (N, 6) in and out."""
        q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
        out = pin.rneaInParallel(1, self._pool, q.T, qd.T, qdd.T)
        # A batch of one comes back as a vector, not a (6, 1) matrix.
        return np.ascontiguousarray(np.reshape(out, (self.n_joints, q.shape[0])).T)

    def friction(self, qd: np.ndarray) -> np.ndarray:
        """Joint friction H(q̇) = F_v·q̇ + F_s·sign(q̇) (report eq. 8, 23), (N, 6)."""
        qd = np.asarray(qd, dtype=float)
        return self.model.damping * qd + self.model.friction * np.sign(qd)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint torques Γ = M q̈ + N q̇ + G + H(q̇) of report eq. (23) for samples (N, 6)."""
        return self.rnea(q, qd, qdd) + self.friction(np.atleast_2d(qd))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques G(q), (N, 6)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        zeros = np.zeros_like(q)
        return self.rnea(q, zeros, zeros)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) (6, 6) with armature, for one configuration (6,)."""
        m = pin.crba(self.model, self._data, np.asarray(q, dtype=float)).copy()
        return np.triu(m) + np.triu(m, 1).T

    def flange_position(self, q: np.ndarray) -> np.ndarray:
        """Flange origin in the world frame (m), (3,) for one configuration (6,)."""
        pin.framesForwardKinematics(self.model, self._data, np.asarray(q, dtype=float))
        return self._data.oMf[self.flange_frame].translation.copy()


def default_rx90(payload: Payload | None = None) -> RobotModel:
    """The Rx90B of ``docs/robot.md`` from the shipped URDF."""
    return RobotModel.load(DEFAULT_URDF, payload)


__all__ += ["default_rx90", "JOINT_NAMES"]
