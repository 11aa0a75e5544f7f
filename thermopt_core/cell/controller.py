"""The controller's motion generator: profiles prepared one motion at a time (report Fig. 2).

A real controller prepares each point-to-point motion only shortly before it starts, with its
own models of the robot (the payload it is *told* about) and of the temperature. This planner
does the same; it never sees the rest of the cycle, so the thermal budget of a whole cycle is
only ever shared out through the resources of sub-problem (6).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from ..errors import InvalidInput
from ..profiles import Profile, SplineOptions, bang_zero_bang, spline_optimum
from ..robot import Payload, RobotModel
from ..thermal import ThermalModel
from .protocol import MotionCommand
from .task import ResolvedMotion

__all__ = ["MotionPlanner"]


class MotionPlanner:
    """Profiles for commanded motions with the planner's robot and thermal models (LRU-cached)."""

    def __init__(self, robot: RobotModel, thermal: ThermalModel | None = None, cache_size: int = 256) -> None:
        self.robot = robot
        self.thermal = thermal
        self._robots: dict[tuple[float, float], RobotModel] = {}
        self._payloads: dict[int, float] = {}
        self._cache: OrderedDict[tuple, Profile] = OrderedDict()
        self._cache_size = cache_size

    def robot_for(self, motion: ResolvedMotion, command: MotionCommand | None = None) -> RobotModel:
        """The planner's robot carrying this motion's part: the command's ``payload_kg`` when it
        gives one, else the mass :meth:`set_payloads` identified, else the task's declaration."""
        mass = None if command is None else command.payload_kg
        if mass is None:
            mass = self._payloads.get(motion.index, motion.declared_payload_kg)
        return self.robot_for_payload(mass, motion.payload_com_m)

    def set_payloads(self, payloads: dict[int, float]) -> None:
        """Plan each listed motion (cycle index → kg) with that part mass instead of the task's
        declaration (an identified payload); the profile cache is emptied when they change."""
        new = {int(k): float(v) for k, v in payloads.items()}
        if new != self._payloads:
            self._payloads = new
            self._cache.clear()

    def robot_for_payload(self, mass_kg: float, com_m: float = 0.05) -> RobotModel:
        """The planner's robot with a point payload ``mass_kg`` at ``com_m`` beyond the flange."""
        key = (mass_kg, com_m)
        if key not in self._robots:
            self._robots[key] = self.robot.with_payload(Payload.point_mass(*key))
        return self._robots[key]

    def prepare(self, motion: ResolvedMotion, command: MotionCommand) -> Profile:
        """The profile of ``motion`` for ``command`` (a bang-zero-bang or the sub-problem-(6) optimum)."""
        key = (motion.index, command)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        robot = self.robot_for(motion, command)
        if command.generator == "bzb":
            desc = (command.descriptor or motion.motion.descriptor).to_motion_descriptor()
            profile = bang_zero_bang(robot, motion.path, desc)
        else:
            if self.thermal is None:
                raise InvalidInput("generator 'spline' needs the controller's thermal model")
            resource = None if command.resource_ks is None else np.asarray(command.resource_ks, dtype=float)
            # The command's knots, nothing refined beyond them: the optimiser tabulates each motion
            # on 17+ resources, and a limit-bound refinement costs 5–10 solves (docs/profiles-spline.md).
            options = SplineOptions(
                knots=command.knots,
                zero_end_acceleration=command.zero_end_acceleration,
                limit_margin=command.limit_margin,
                limit_bound_knots=0,
            )
            profile = spline_optimum(robot, motion.path, self.thermal, resource, options).profile
        self._cache[key] = profile
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return profile
