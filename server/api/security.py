"""Cross-site request forgery: a state-changing request must be JSON-typed and same-origin.

A page on another site can make the operator's browser send a ``POST`` with a ``text/plain`` or
form body (no preflight) to a service on 127.0.0.1. Browsers always send ``Origin`` on such
requests, so: a write whose ``Origin`` (or, without one, ``Referer``) is not this service's own
(the request's ``Host``) nor in ``THERMOPT_ALLOWED_ORIGINS`` is refused 403; a write with a body
that is not ``application/json`` is refused 415 (a cross-site JSON request needs a preflight the
service never grants). Clients that are not browsers (curl, a PLC) send neither header and pass.
The Host header itself is checked by Starlette's ``TrustedHostMiddleware`` (DNS rebinding).
"""

from __future__ import annotations

import json
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

__all__ = ["SameOriginWrites", "WRITE_METHODS"]

WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
_DEFAULT_PORTS = {"http": "80", "https": "443", "ws": "80", "wss": "443"}


def _netloc(url: str) -> str | None:
    """``host:port`` of an origin or URL, the default port dropped; None if it has no host."""
    try:
        parts = urlsplit(url)
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if not host or parts.scheme not in _DEFAULT_PORTS:
        return None
    host = f"[{host}]" if ":" in host else host
    return host if port is None or str(port) == _DEFAULT_PORTS[parts.scheme] else f"{host}:{port}"


def _host_netloc(host_header: str) -> str:
    host = host_header.strip().lower()
    for default in (":80", ":443"):
        if host.endswith(default):
            return host[: -len(default)]
    return host


def is_json_type(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


class SameOriginWrites:
    """Refuse cross-origin or non-JSON state-changing requests (403 / 415, problem+json)."""

    def __init__(self, app: ASGIApp, allowed_origins: list[str]) -> None:
        self.app = app
        self.allowed = {n for n in (_netloc(o) for o in allowed_origins) if n is not None}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in WRITE_METHODS:
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers") or []}
        refusal = self._refusal(headers)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        status, field, message = refusal
        await _problem(send, scope, status, field, message)

    def _refusal(self, headers: dict[str, str]) -> tuple[int, str, str] | None:
        own = _host_netloc(headers.get("host", ""))
        for name in ("origin", "referer"):
            if name not in headers:
                continue
            source = _netloc(headers[name])
            if source is None or (source != own and source not in self.allowed):
                return (
                    403,
                    f"header.{name.capitalize()}",
                    f"a state-changing request from {headers[name][:200]!r} is not from this service's"
                    " own pages (THERMOPT_ALLOWED_ORIGINS lists the other origins allowed)",
                )
            break  # Origin decides when present; Referer only without it
        content_type = headers.get("content-type")
        has_body = headers.get("content-length", "0") not in ("", "0") or "transfer-encoding" in headers
        if (content_type is not None or has_body) and not is_json_type(content_type or ""):
            return (
                415,
                "header.Content-Type",
                f"state-changing requests take application/json, got {(content_type or 'none')[:100]!r}",
            )
        return None


async def _problem(send: Send, scope: Scope, status: int, field: str, message: str) -> None:
    title = {403: "Forbidden", 415: "Unsupported Media Type"}[status]
    body = json.dumps(
        {
            "type": "about:blank",
            "title": title,
            "status": status,
            "detail": f"{field}: {message}",
            "instance": scope.get("path"),
            "errors": [{"field": field, "message": message}],
        }
    ).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/problem+json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
