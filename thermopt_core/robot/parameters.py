"""Stäubli Rx90B parameters, from ``shared/reference/rx90-parameters.md``.

Every number carries the sheet's tag in ``docs/robot.md``: [S] sourced, [S?] weakly sourced,
[A] assumed, [D] derived. Frames are Khalil–Dombre modified-DH link frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidInput

__all__ = ["JointParameters", "LinkInertial", "MdhRow", "Rx90Parameters", "Payload"]


@dataclass(frozen=True)
class MdhRow:
    """One row of the Khalil modified-DH table: T(j-1, j) = Rot(x, α)·Trans(x, d)·Rot(z, θ)·Trans(z, r).

    θ = q + ``offset``: q is the controller's joint value (Stäubli zero: the arm vertical).
    """

    alpha: float
    d: float
    r: float
    offset: float = 0.0


@dataclass(frozen=True)
class LinkInertial:
    """Mass (kg), centre of mass (m, link frame) and diagonal inertia about the CoM (kg·m²)."""

    mass: float
    com: tuple[float, float, float]
    inertia_diag: tuple[float, float, float]


@dataclass(frozen=True)
class JointParameters:
    """Limits, actuator and friction parameters of one joint (joint side)."""

    lower: float  # rad
    upper: float  # rad
    velocity: float  # rad/s
    peak_torque: float  # N·m
    rated_torque: float  # N·m
    gear_ratio: float
    armature: float  # kg·m², N²·J_m on the joint side
    viscous: float  # N·m·s/rad
    coulomb: float  # N·m


@dataclass(frozen=True)
class Payload:
    """A rigid payload at the flange: mass (kg), CoM (m, flange frame), inertia about CoM (kg·m², 3×3)."""

    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),) * 3

    def __post_init__(self) -> None:
        if not math.isfinite(self.mass) or self.mass < 0:
            raise InvalidInput(f"payload.mass must be a finite number >= 0 kg, got {self.mass}")
        inertia = np.asarray(self.inertia, dtype=float)
        if inertia.shape != (3, 3):
            raise InvalidInput(f"payload.inertia must be 3×3, got shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T):
            raise InvalidInput("payload.inertia must be symmetric")
        if np.linalg.eigvalsh(inertia).min() < -1e-12:
            raise InvalidInput("payload.inertia must be positive semi-definite")
        if len(self.com) != 3 or not all(math.isfinite(c) for c in self.com):
            raise InvalidInput(f"payload.com must be 3 finite numbers (m), got {self.com}")

    @classmethod
    def point_mass(cls, mass: float, offset: float = 0.05) -> Payload:
        """A point mass ``offset`` metres beyond the flange along its z axis (the sheet's nominal part)."""
        return cls(mass=mass, com=(0.0, 0.0, offset))


def _deg(x: float) -> float:
    return math.radians(x)


@dataclass(frozen=True)
class Rx90Parameters:
    """The complete parameter set the URDF is written from."""

    shoulder_height: float = 0.42  # m, J2 axis above the mounting face [S]
    flange_offset: float = 0.085  # m, wrist centre to flange along z6 [S]
    mdh: tuple[MdhRow, ...] = (
        MdhRow(0.0, 0.0, 0.0),
        MdhRow(math.pi / 2, 0.0, 0.0, math.pi / 2),  # Khalil's θ2 = 0 is the arm horizontal
        MdhRow(0.0, 0.45, 0.0, -math.pi / 2),  # D3 [S?]
        MdhRow(-math.pi / 2, 0.0, 0.45),  # RL4 [S?]
        MdhRow(math.pi / 2, 0.0, 0.0),
        MdhRow(-math.pi / 2, 0.0, 0.0),
    )
    base: LinkInertial = LinkInertial(45.0, (0.0, 0.0, 0.2), (1.0, 1.0, 0.8))
    links: tuple[LinkInertial, ...] = (
        LinkInertial(30.0, (0.0, 0.0, -0.12), (0.60, 0.60, 0.45)),
        LinkInertial(14.0, (0.20, 0.0, 0.0), (0.06, 0.40, 0.38)),
        LinkInertial(8.0, (0.0, 0.05, 0.0), (0.07, 0.05, 0.07)),
        LinkInertial(5.0, (0.0, 0.0, -0.18), (0.07, 0.07, 0.012)),
        LinkInertial(1.5, (0.0, 0.0, 0.0), (0.004, 0.004, 0.003)),
        LinkInertial(0.2, (0.0, 0.0, 0.075), (1e-4, 1e-4, 1.5e-4)),
    )
    joints: tuple[JointParameters, ...] = field(
        default_factory=lambda: (
            JointParameters(_deg(-160), _deg(160), _deg(236), 320, 160, 90, 1.2, 16.0, 14.0),
            JointParameters(_deg(-137.5), _deg(137.5), _deg(200), 250, 125, 100, 1.2, 11.0, 16.0),
            JointParameters(_deg(-142.5), _deg(142.5), _deg(286), 120, 60, 75, 0.35, 4.0, 12.0),
            JointParameters(_deg(-270), _deg(270), _deg(401), 35, 18, 50, 0.08, 1.7, 3.7),
            JointParameters(_deg(-105), _deg(120), _deg(320), 30, 15, 65, 0.10, 2.8, 4.5),
            JointParameters(_deg(-270), _deg(270), _deg(580), 12, 6, 36, 0.03, 1.0, 0.45),
        )
    )
