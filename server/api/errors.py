"""Every error as application/problem+json (RFC 9457) naming the field and the reason."""

from __future__ import annotations

import logging
import sqlite3

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..schemas.common import NO_CONTROL
from ..schemas.jobs import JOB_KINDS
from ..store.errors import (
    Conflict,
    NotFound,
    PreconditionFailed,
    StoreError,
    StoreFull,
    StoreUnavailable,
    store_fault,
)
from .logs import RateLimitedLog
from .strict_json import BodyProblem

__all__ = ["ApiError", "RETRY_AFTER_S", "install_error_handlers", "problem"]

log = logging.getLogger("thermopt.api")
_faults = RateLimitedLog(log, period_s=30.0)  # a failing store is logged once per cause and period
RETRY_AFTER_S = 2

_TITLES = {
    400: "Bad Request",
    401: "Unauthorized",
    404: "Not Found",
    405: "Method Not Allowed",
    409: "Conflict",
    412: "Precondition Failed",
    403: "Forbidden",
    413: "Content Too Large",
    415: "Unsupported Media Type",
    422: "Unprocessable Content",
    500: "Internal Server Error",
    503: "Service Unavailable",
    507: "Insufficient Storage",
}


class ApiError(Exception):
    """An error a route raises on purpose: status, detail and the offending fields."""

    def __init__(
        self,
        status: int,
        detail: str,
        errors: list[tuple[str, str]] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status, self.detail, self.errors, self.headers = status, detail, errors or [], headers


def problem(
    status: int,
    detail: str,
    request: Request | None = None,
    errors: list[tuple[str, str]] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    body = {
        "type": "about:blank",
        "title": _TITLES.get(status, "Error"),
        "status": status,
        "detail": detail,
        "instance": None if request is None else request.url.path,
        "errors": [{"field": f, "message": m} for f, m in errors or []],
    }
    return JSONResponse(body, status_code=status, media_type="application/problem+json", headers=headers)


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in JOB_KINDS and out == "body":
            # the discriminator tag of the job union (pydantic's ("body", "monitor", "hours")): the
            # client wrote {"kind": "monitor", "hours": 0}, so the field is body.hours
            continue
        elif isinstance(part, str) and (
            part.startswith(("list[", "constrained-", "function-"))
            or part
            in (
                "float",
                "int",
                "str",
                "bool",
                "dict",
                "list",
            )
        ):
            continue  # the branch of a union (float | list[float]) pydantic tried
        else:
            out += f".{part}" if out else str(part)
    return out


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors: list[tuple[str, str]] = []
        for e in exc.errors():
            msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
            if (
                e.get("type") == "string_pattern_mismatch"
                and (e.get("ctx") or {}).get("pattern") == NO_CONTROL
            ):
                msg = "control characters (NUL, newline, tab, escape, DEL) are not allowed"
            loc = _loc(tuple(e.get("loc", ())))
            # model validators report "field: reason"; put the field where a client looks for it
            if ": " in msg and e.get("type") == "value_error":
                field, msg = msg.split(": ", 1)
                loc = f"{loc}.{field}" if loc else field
            if (loc, msg) not in errors:
                errors.append((loc, msg))
        detail = "; ".join(f"{f}: {m}" for f, m in errors) or "invalid request"
        return problem(422, detail, request, errors)

    @app.exception_handler(ApiError)
    async def _api(request: Request, exc: ApiError) -> JSONResponse:
        return problem(exc.status, exc.detail, request, exc.errors, exc.headers)

    @app.exception_handler(StoreError)
    async def _store(request: Request, exc: StoreError) -> JSONResponse:
        return _store_problem(request, exc)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if isinstance(exc, BodyProblem):  # a duplicate key, an integer too long to read
            return problem(exc.status_code, exc.detail, request, exc.errors)
        if exc.status_code == 400 and isinstance(exc.__cause__, RecursionError):
            # FastAPI's JSON decoding gives up on deep nesting; that is invalid input, not a bad request
            message = "JSON nested too deeply"
            return problem(422, f"body: {message}", request, [("body", message)])
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no resource at {request.url.path}; the API is under /api/v1 (see /docs)"
        return problem(exc.status_code, detail, request, headers=getattr(exc, "headers", None))

    @app.exception_handler(sqlite3.Error)
    async def _sqlite(request: Request, exc: sqlite3.Error) -> JSONResponse:
        fault = store_fault(exc)  # by sqlite3 error code, not by message text
        if fault is not None:
            return _store_problem(request, fault)
        log.exception("store error on %s %s", request.method, request.url.path)
        return problem(500, f"store error ({type(exc).__name__}); the server log has the details", request)

    @app.exception_handler(OSError)
    async def _os(request: Request, exc: OSError) -> JSONResponse:
        fault = store_fault(exc)
        if fault is not None:
            return _store_problem(request, fault)
        log.exception("OS error on %s %s", request.method, request.url.path)
        return problem(500, f"internal error ({type(exc).__name__}); the server log has the details", request)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:  # pragma: no cover
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem(500, f"internal error ({type(exc).__name__}); the server log has the details", request)


def _store_problem(request: Request, exc: StoreError) -> JSONResponse:
    """404 / 409 for what the request asked; 503 + Retry-After, 507 for what the store cannot do."""
    if isinstance(exc, StoreUnavailable | StoreFull):
        status = 507 if isinstance(exc, StoreFull) else 503
        _faults.error(str(exc), "%s %s: %s", request.method, request.url.path, exc)
        headers = {"Retry-After": str(RETRY_AFTER_S)} if status == 503 else None
        return problem(status, str(exc), request, [("store", str(exc))], headers)
    if isinstance(exc, PreconditionFailed):  # with the current ETag, so a client can re-read and retry
        headers = {"ETag": exc.etag} if exc.etag else None
        return problem(412, str(exc), request, [(exc.field, str(exc))] if exc.field else None, headers)
    status = 404 if isinstance(exc, NotFound) else 409 if isinstance(exc, Conflict) else 500
    return problem(status, str(exc), request, [(exc.field, str(exc))] if exc.field else None)
