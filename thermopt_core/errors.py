"""The core's error base: every error thermopt_core raises on purpose derives from :class:`ThermoptError`.

Callers (the CLI, the service) catch ``ThermoptError`` for "bad input or an impossible request"
and let anything else (a bug) surface. The concrete classes keep their ``ValueError`` base too,
so code written against the old hierarchy keeps working.
"""

from __future__ import annotations

__all__ = ["InvalidInput", "ThermoptError"]


class ThermoptError(Exception):
    """An error thermopt raises on purpose: invalid input, limits, data that cannot be used."""


class InvalidInput(ThermoptError, ValueError):
    """A value outside what the function accepts (a limit, a shape, a setting): the message names it."""
