"""Geometric paths in joint space and the robot's dynamics along them (report §4.2.1)."""

from .dynamics import PathCoefficients, path_coefficients
from .geometry import (
    JointLimitError,
    JointPath,
    LinearPath,
    PathSample,
    ViaPointPath,
    check_path_limits,
)

__all__ = [
    "JointLimitError",
    "JointPath",
    "LinearPath",
    "PathCoefficients",
    "PathSample",
    "ViaPointPath",
    "check_path_limits",
    "path_coefficients",
]
