"""The "real" Rx90 of the simulated cell: the robot the planner's catalogue model is wrong about.

The simulator and the identification experiments run this robot; planners and optimisers use
:func:`~thermopt_core.robot.default_rx90`. The gearbox friction of a real arm differs from the
catalogue values (wear, grease, temperature): here viscous friction is 10 % higher and Coulomb
friction 8 % lower than the planner thinks [A] (docs/robot.md).
"""

from __future__ import annotations

from .model import RobotModel, default_rx90
from .parameters import Payload

__all__ = [
    "CONTROLLER_PERIOD_S",
    "HARDWARE_VISCOUS_SCALE",
    "HARDWARE_COULOMB_SCALE",
    "simulated_hardware_rx90",
]

# The CS8 controller samples joints, torques and velocities and steps its motion generator every
# 4 ms: the one home of the tick for the simulated cell, the planners' predictions and exports.
CONTROLLER_PERIOD_S = 0.004

HARDWARE_VISCOUS_SCALE = 1.10
HARDWARE_COULOMB_SCALE = 0.92


def simulated_hardware_rx90(payload: Payload | None = None) -> RobotModel:
    """The simulated cell's true robot (friction off the catalogue), optionally carrying ``payload``."""
    base = default_rx90()
    robot = base.with_friction(base.viscous * HARDWARE_VISCOUS_SCALE, base.coulomb * HARDWARE_COULOMB_SCALE)
    return robot.with_payload(payload) if payload is not None else robot
