"""What a controller's limit event names: the motion (by its segment's label) and the joint.

The simulated controller (and a real one's log) reports ``"<motion label>: joint_<k> torque above
its peak (… N·m)"`` or ``"…: joint_<k> velocity above its limit (… rad/s)"``.
"""

from __future__ import annotations

import re

from ..cell import CycleMeasurement

__all__ = ["event_joint", "event_motion"]


def event_motion(event: str, m: CycleMeasurement) -> int | None:
    """The motion index a controller event names (``"<label>: ..."``), by the segments' labels."""
    label = event.split(":", 1)[0]
    for seg in m.segments:
        if seg.kind == "motion" and seg.label == label:
            return seg.motion_index
    return None


def event_joint(event: str) -> int | None:
    """The 0-based joint index a controller event names (``"...: joint_<k> ..."``), if any."""
    match = re.search(r"joint_(\d+)", event)
    return None if match is None else int(match.group(1)) - 1
