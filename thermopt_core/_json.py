"""JSON read strictly, for every file and body the library takes: a key given twice in one object
is an error (``json.loads`` keeps the last one silently)."""

from __future__ import annotations

import json
from typing import Any

__all__ = ["DuplicateKeyError", "strict_loads"]


class DuplicateKeyError(ValueError):
    """A key given twice in one JSON object; ``key`` is that key."""

    def __init__(self, key: str) -> None:
        super().__init__(f"the key {key!r} appears twice in one object (the last would win)")
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise DuplicateKeyError(key)
        out[key] = value
    return out


def strict_loads(text: str) -> Any:
    """``json.loads`` refusing duplicate keys (:class:`DuplicateKeyError`); its other errors as is."""
    return json.loads(text, object_pairs_hook=_unique_keys)
