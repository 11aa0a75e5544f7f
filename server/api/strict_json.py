"""JSON request bodies read strictly: a key given twice, or an integer too long to read, is a 422.

``json.loads`` keeps the last of two equal keys silently (``{"name": "a", "name": "b"}`` is
``{"name": "b"}``), and refuses an integer of more than ``sys.get_int_max_str_digits()`` digits
with a ValueError that FastAPI answers 400 "There was an error parsing the body". Every API router
uses :class:`StrictJsonRoute`, whose request parses the body with both checks; the app's handler
for HTTP exceptions answers :class:`BodyProblem` as a 422 naming the key or the number.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException

from thermopt_core._json import DuplicateKeyError, strict_loads

__all__ = ["BodyProblem", "StrictJsonRequest", "StrictJsonRoute", "loads"]


class BodyProblem(HTTPException):
    """A body that is JSON but not one the API reads (FastAPI re-raises HTTP exceptions as they are)."""

    def __init__(self, message: str, field: str = "body") -> None:
        super().__init__(422, f"{field}: {message}")
        self.errors = [(field, message)]


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:  # over the interpreter's digit limit (4300 by default)
        digits = len(text.lstrip("-"))
        raise BodyProblem(
            f"a number with {digits} digits (more than {sys.get_int_max_str_digits()}); no field takes one"
        ) from None


def loads(body: bytes | str) -> Any:
    """``json.loads`` refusing duplicate keys and over-long integers (:class:`BodyProblem`)."""
    try:
        return strict_loads(body, root="body", parse_int=_integer)
    except DuplicateKeyError as exc:
        raise BodyProblem(
            f"the key {exc.key!r} appears twice in one object (which one is meant?); give it once", exc.path
        ) from None


class StrictJsonRequest(Request):
    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            self._json = loads(await self.body())
        return self._json


class StrictJsonRoute(APIRoute):
    """An APIRoute whose JSON body is parsed by :func:`loads`."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            return await handler(StrictJsonRequest(request.scope, request.receive))

        return strict_handler
