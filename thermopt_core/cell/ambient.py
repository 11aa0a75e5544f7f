"""Ambient temperature of a cell over time: a constant, linear ramps and a day's sinusoidal curve.

T_a(t) = base + Σ ramps + A·cos(2π(t/3600 − peak_h)/24), a ramp adding ``delta_k`` linearly over
[start, start + duration] and holding it after; t in s from the cell's start.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..errors import InvalidInput

__all__ = ["AmbientProfile", "AmbientRamp"]


class AmbientRamp(BaseModel):
    """``delta_k`` K added linearly from ``start_h`` over ``duration_h`` hours, then held."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    delta_k: float = Field(..., ge=-40, le=40)
    start_h: float = Field(0.0, ge=0, le=1000)
    duration_h: float = Field(1.0, gt=0, le=1000)


class AmbientProfile(BaseModel):
    """The workshop's temperature (°C) as a function of the cell's time (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    base_c: float = Field(25.0, ge=-20, le=60)
    ramps: tuple[AmbientRamp, ...] = ()
    daily_amplitude_k: float = Field(0.0, ge=0, le=20)
    daily_peak_h: float = Field(15.0, ge=0, lt=24)

    @field_validator("ramps")
    @classmethod
    def _few_ramps(cls, v: tuple[AmbientRamp, ...]) -> tuple[AmbientRamp, ...]:
        if len(v) > 50:
            raise InvalidInput("at most 50 ramps")
        return v

    @classmethod
    def constant(cls, t_c: float) -> AmbientProfile:
        return cls(base_c=t_c)

    @classmethod
    def ramp(cls, base_c: float, delta_k: float, start_h: float, duration_h: float) -> AmbientProfile:
        return cls(
            base_c=base_c, ramps=(AmbientRamp(delta_k=delta_k, start_h=start_h, duration_h=duration_h),)
        )

    @property
    def is_constant(self) -> bool:
        return not self.ramps and self.daily_amplitude_k == 0

    def at(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """T_a (°C) at ``t_s`` s (scalar or array)."""
        t_h = np.asarray(t_s, dtype=float) / 3600.0
        out = np.full_like(t_h, self.base_c)
        for r in self.ramps:
            out = out + r.delta_k * np.clip((t_h - r.start_h) / r.duration_h, 0.0, 1.0)
        if self.daily_amplitude_k:
            out = out + self.daily_amplitude_k * np.cos(2 * math.pi * (t_h - self.daily_peak_h) / 24.0)
        return float(out) if out.ndim == 0 else out
