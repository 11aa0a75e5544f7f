"""Shared output helpers of the CLI subcommands."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..jsonable import jsonable
from ..seeds import SEED_MAX
from ..thermal import ThermalModel


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def print_json(obj: Any) -> None:
    """Print ``obj`` as one JSON document (numpy arrays become lists, NaN and ±inf null)."""
    print(json.dumps(jsonable(obj), default=_default, indent=2, allow_nan=False))


def thermal_with_t_max(model: ThermalModel, t_max_c: float | None) -> ThermalModel:
    """``model`` with every point's T_max set to ``t_max_c`` (°C; ``None``: unchanged).

    A non-finite value, one not above T_amb + γ of some point, or one far above the model's
    identification (:meth:`ThermalModel.extrapolation`) is refused naming ``--t-max`` (a
    ``UsageError``: exit status 2)."""
    from . import UsageError

    if t_max_c is None:
        return model
    if not math.isfinite(t_max_c):
        raise UsageError(f"--t-max: must be a finite temperature in °C, got {t_max_c}")
    floor = model.t_amb_c + model.gamma
    if np.any(t_max_c <= floor):
        i = int(np.argmax(floor))
        raise UsageError(
            f"--t-max: {t_max_c:g} °C is not above T_amb + γ = {floor[i]:.1f} °C at {model.point_names[i]}; "
            "no cycle can respect it"
        )
    limited = model.with_limits(t_max_c=t_max_c)
    why = limited.extrapolation()
    if why is not None:
        raise UsageError(f"--t-max: {why}")
    return limited


def seed_arg(text: str) -> int:
    """An argparse type: a random seed, an integer in [0, 2³² − 1] (numpy's range)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in [0, 2^32 - 1], got {value}")
    return value
