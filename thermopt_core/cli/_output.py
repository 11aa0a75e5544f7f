"""Shared output helpers of the CLI subcommands."""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def print_json(obj: Any) -> None:
    """Print ``obj`` as one JSON document (numpy arrays become lists)."""
    print(json.dumps(obj, default=_default, indent=2))
