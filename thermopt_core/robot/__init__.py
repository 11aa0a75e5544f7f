"""The Stäubli Rx90B: parameters, URDF and the Pinocchio-based rigid-body model."""

from .hardware import CONTROLLER_PERIOD_S, simulated_hardware_rx90
from .model import FLAT_CONFIGURATION, JOINT_NAMES, JointLimitError, RobotModel, default_rx90
from .parameters import Payload, Rx90Parameters
from .urdf import DEFAULT_URDF, render_urdf

__all__ = [
    "CONTROLLER_PERIOD_S",
    "DEFAULT_URDF",
    "FLAT_CONFIGURATION",
    "JOINT_NAMES",
    "JointLimitError",
    "Payload",
    "RobotModel",
    "Rx90Parameters",
    "default_rx90",
    "render_urdf",
    "simulated_hardware_rx90",
]
