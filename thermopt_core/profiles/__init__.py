"""Motion profile generators along a fixed path (report §4): bang-zero-bang, the analytic
1-DOF optimum, the cubic-spline SQP optimum, and the per-motion sub-problem (eq. 6)."""

from .base import Profile, ProfileSample, TimeLaw

__all__ = ["Profile", "ProfileSample", "TimeLaw"]
