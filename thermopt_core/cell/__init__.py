"""The robot cell (report §3.1, §6.1): task format, built-in tasks, and the simulated cell."""

from .builtin import BUILTIN_TASKS, builtin_task, task_from_name_or_file
from .controller import MotionPlanner
from .protocol import Cell, CycleCommand, CycleMeasurement, MotionCommand, SegmentRecord, TrueThermalState
from .simulator import CellSettings, SimulatedCell
from .task import Descriptor, Gripper, Motion, Pause, PlcWait, ResolvedMotion, Task, TaskError, load_task

__all__ = [
    "Cell",
    "CellSettings",
    "CycleCommand",
    "CycleMeasurement",
    "MotionCommand",
    "MotionPlanner",
    "SegmentRecord",
    "SimulatedCell",
    "TrueThermalState",
    "BUILTIN_TASKS",
    "Descriptor",
    "Gripper",
    "Motion",
    "Pause",
    "PlcWait",
    "ResolvedMotion",
    "Task",
    "TaskError",
    "builtin_task",
    "load_task",
    "task_from_name_or_file",
]
