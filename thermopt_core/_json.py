"""JSON read strictly, for every file and body the library takes: a key given twice in one object
is an error (``json.loads`` keeps the last one silently), named by its path."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

__all__ = ["DuplicateKeyError", "strict_loads"]


class DuplicateKeyError(ValueError):
    """A key given twice in one JSON object: ``key``, and ``path`` to it (``body.cycle[2].name``)."""

    def __init__(self, key: str, path: str) -> None:
        super().__init__(f"the key {key!r} appears twice in one object (the last would win)")
        self.key, self.path = key, path


class _Duplicated(dict):
    """An object that had ``key`` twice (raised once the path to it is known)."""

    key: str


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            dup = _Duplicated(pairs)
            dup.key = key
            return dup
        out[key] = value
    return out


def _find_duplicate(value: Any, path: str) -> tuple[str, str] | None:
    """The path of the first key given twice and the key, else None."""
    if isinstance(value, _Duplicated):
        return f"{path}.{value.key}" if path else value.key, value.key
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        if isinstance(v, dict | list):
            sub = f"{path}[{k}]" if isinstance(k, int) else (f"{path}.{k}" if path else str(k))
            found = _find_duplicate(v, sub)
            if found is not None:
                return found
    return None


def strict_loads(text: str | bytes, root: str = "", parse_int: Callable[[str], Any] | None = None) -> Any:
    """``json.loads`` refusing duplicate keys (:class:`DuplicateKeyError`, its path from ``root``);
    ``parse_int`` as in ``json.loads``; its other errors as they are."""
    seen: list[bool] = []

    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out = _object(pairs)
        if isinstance(out, _Duplicated):
            seen.append(True)
        return out

    value = json.loads(text, object_pairs_hook=hook, parse_int=parse_int)
    if seen:
        path, key = _find_duplicate(value, root) or (root, "?")
        raise DuplicateKeyError(key, path)
    return value
